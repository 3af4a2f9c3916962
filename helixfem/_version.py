"""The version of helixfem (pyproject.toml's)."""

__version__ = "0.1.0"
