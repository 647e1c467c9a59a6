"""Shared utilities (layer 0): atomic output, shipped data paths, progress bars and the one set of value checks."""
