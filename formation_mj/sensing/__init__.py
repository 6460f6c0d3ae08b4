"""Sensing, estimation, perception and communication between the plant and the controllers.

:mod:`formation_mj.sensing.layer` is what the loop calls; the sensor models
(:mod:`~formation_mj.sensing.sensors`), the EKF (:mod:`~formation_mj.sensing.ekf`)
and the rest work on plain arrays (docs/sensing.md).
"""
