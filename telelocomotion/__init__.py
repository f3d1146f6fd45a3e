"""Analysis of recorded runs: ``from telelocomotion import load_run`` (docs/analysis.md)."""

from telelocomotion.runs import Run, load_run

__all__ = ["Run", "load_run"]
