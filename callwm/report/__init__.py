"""Plots, tables and the experiment report."""
