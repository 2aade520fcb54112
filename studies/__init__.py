"""Experiments, one module each, run as ``python -m studies.NAME``."""
