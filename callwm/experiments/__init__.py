"""Experiments: many training runs under one budget, above ``marl`` and ``report``.

``compare`` (``callwm compare``) trains and evaluates every information setting under
the same seeds and budget and writes the report; ``sweep`` (``callwm sweep``) varies one
config value (e.g. ``comm.c``) and plots return and bandwidth against it; ``jobs`` runs
the training runs of either, several at once.
"""
