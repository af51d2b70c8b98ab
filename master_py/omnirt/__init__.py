"""omnirt: the master side of a distributed runtime for holonomic robot bases."""

__all__ = ["__version__"]

__version__ = "0.1.0"
