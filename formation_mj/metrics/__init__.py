"""Run metrics (``metrics.json``) computed from a record."""

from formation_mj.metrics.compute import TIMING_KEYS, compute_metrics

__all__ = ["TIMING_KEYS", "compute_metrics"]
