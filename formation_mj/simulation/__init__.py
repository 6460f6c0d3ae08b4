"""The closed loop: a prepared scenario run into a preallocated record."""

from formation_mj.simulation.loop import Prepared, Record, prepare, simulate

__all__ = ["Prepared", "Record", "prepare", "simulate"]
