"""Measurement programs: each prints one JSON object that ``scripts/results.py record``
files under results/. Run from the repository root, ``python -m scripts.measure.NAME``;
each takes ``--help``."""
