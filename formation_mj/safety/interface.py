"""The safety-filter seam: what a filter gets, does and declares.

A safety filter sits between the controller and the plant: each control
step it takes the controller's (nominal) wheel commands and returns the ones
that go to the plant. It is a class, found by name through the registry
(:mod:`formation_mj.scenario.registry`, kind ``SAFETY``: built in, or a
package's entry point in the group ``formation_mj.safety_filters``), with
this shape:

.. code-block:: python

    class MyFilter:
        description = "one line for `formation-mj controllers`"
        signals = (Signal("my_delta", "rad/s", "what it is", group="panel"),)
        metrics = ()                           # RobotMetric reductions of its signals

        @classmethod
        def parse_config(cls, table, key):     # optional: its [safety.<name>] table
            ...                                # raise Invalid(key path, problem)

        def reset(self, setup: ControlSetup) -> None: ...
        def filter(self, obs: Observation, cmd: np.ndarray, signals: np.ndarray) -> None: ...
        def summary(self) -> dict: ...

The loop (:func:`formation_mj.simulation.simulate`) builds one instance per
run with no arguments and calls ``reset`` once with the same
:class:`~formation_mj.control.interface.ControlSetup` the controller gets,
except that ``setup.config`` is the filter's own validated table. Each
control step, after the controller's step, ``filter`` gets the same
:class:`~formation_mj.control.interface.Observation` the controller saw
and overwrites ``cmd`` (robots, 2) [rad/s], which holds the controller's
commands on entry, with the commands to send, and fills ``signals``
(len(signals), robots) with this step's values of its declared signals. The
loop still limits the result to the wheel limits (and flags the robot as
saturated if it had to); a filter that raises or returns a non-finite
command ends the run as a failure, with the steps done written.

``summary()`` is called once at the end of the run (also after a failure)
and returns JSON-ready run-level numbers for ``metrics.json`` ``safety``.
One key is shared by every filter: ``infeasible_steps`` (int), the steps on
which it could not keep every constraint, reported as the top-level
``safety_infeasible_steps`` and in the run summary.

Signal names share one namespace with the controller's: a filter whose
signal a controller already declares cannot run with that controller.
Like the controllers, a filter never imports mujoco.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from formation_mj.control.interface import ControlSetup, Observation, RobotMetric, Signal


@runtime_checkable
class SafetyFilter(Protocol):
    """The protocol every safety filter implements (see the module docstring)."""

    description: ClassVar[str]
    signals: ClassVar[tuple[Signal, ...]]
    metrics: ClassVar[tuple[RobotMetric, ...]]

    def reset(self, setup: ControlSetup) -> None:
        """Start a run: build the filter's state (``setup.config`` is its own table)."""
        ...

    def filter(self, obs: Observation, cmd: np.ndarray, signals: np.ndarray) -> None:
        """Overwrite the nominal ``cmd`` (robots, 2) [rad/s]; fill ``signals``."""
        ...

    def summary(self) -> dict[str, Any]:
        """Run-level numbers for ``metrics.json`` (with ``infeasible_steps``)."""
        ...
