"""Policies: one folder per policy (``config.py`` dataclass + ``model.py``), composed by ``hierarchical.py``."""
