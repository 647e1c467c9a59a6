"""The package version, in a module that imports nothing (so that anything may import it)."""

__version__ = "0.1.0"
