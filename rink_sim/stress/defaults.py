"""The stress command's defaults and limits, in a module of their own: the CLI's parser reads
them without importing the runner (and with it the safety QP, scipy.sparse and Dask)."""

from __future__ import annotations

MAX_PER_TEAM = 10
"""Largest team size a generated scene uses (the scene format allows 1..10 defenders)."""
DEFAULT_SEEDS = 20
DEFAULT_DURATION = 4.0
