"""Guidance numerics (layer 0): the air corridor, pair and obstacle geometry, obstacle motion and the composite
potential field."""
