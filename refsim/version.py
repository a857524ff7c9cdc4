"""The version of refsim (one place: the package, result.json, checkpoints and exports read it here)."""
__version__ = "0.1.0"
