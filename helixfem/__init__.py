"""helixfem: the clamped elastomer helix unwound through a travelling perversion."""

__version__ = "0.1.0"
