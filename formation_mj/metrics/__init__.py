"""Run metrics (``metrics.json``) computed from a record."""

from formation_mj.metrics.compute import compute_metrics

__all__ = ["compute_metrics"]
