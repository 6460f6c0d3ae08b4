"""Safety filters: between the controllers' wheel commands and the plant.

The seam is :mod:`formation_mj.safety.interface`; the built-in filter is the
CBF-QP of :mod:`formation_mj.safety.cbf` (the math and the solver, plain
arrays) registered as ``cbf`` by :mod:`formation_mj.safety.cbf_filter`.
Nothing here imports mujoco.
"""

from formation_mj.safety.cbf import SOLVERS, CbfFilter, CbfParams, FilterInfo

__all__ = ["SOLVERS", "CbfFilter", "CbfParams", "FilterInfo"]
