"""The world: the robot model, the scene, the two plants and their contacts.

:mod:`~formation_mj.world.geometry` (fleet geometry, angle wrap, spatial
index) imports no mujoco, so the controllers may use it; the other modules
do import it.
"""
