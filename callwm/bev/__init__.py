"""Visibility and per-agent semantic bird's-eye-view rasters."""
