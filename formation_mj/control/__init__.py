"""Controllers of Cosic et al. 2013: pure numpy over arrays of all robots (no mujoco)."""
