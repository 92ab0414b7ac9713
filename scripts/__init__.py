"""Programs beside the package, run from the repository root: ``python scripts/results.py``
files measurements under results/ and renders the docs' tables from them;
``python -m scripts.measure.NAME`` are the studies whose JSON results/ holds."""
