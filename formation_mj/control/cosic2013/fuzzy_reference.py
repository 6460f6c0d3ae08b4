"""The OAC and VAC built independently with scikit-fuzzy: the tests' reference.

:func:`build_skfuzzy_oac` and :func:`build_skfuzzy_vac` build the same
controllers as :class:`~formation_mj.control.cosic2013.fuzzy.ObstacleFuzzy`
and :class:`~formation_mj.control.cosic2013.fuzzy.VehicleFuzzy` from the
same :class:`~formation_mj.control.cosic2013.fuzzy_design.FuzzyDesign`,
with ``skfuzzy.control`` (Antecedents, Consequent, Rules, ControlSystem);
:func:`evaluate_skfuzzy` runs ``ControlSystemSimulation.compute()`` one input
at a time. The tests hold the compiled kernel against it, and
``formation-mj bench`` measures both. scikit-fuzzy is imported inside the
functions only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_mj.control.cosic2013.fuzzy_design import (
    BEARING_LABELS,
    DISTANCE_LABEL,
    OAC_RULES,
    OUTPUT_LABELS,
    VAC_RULES,
    VELOCITY_LABELS,
    FuzzyDesign,
    Trapezoid,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    from skfuzzy.control import ControlSystem

def _skfuzzy_variables(design: FuzzyDesign, activation_distance: float) -> dict[str, Any]:
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    def terms(var: Any, labels: Sequence[str], sets: Sequence[Trapezoid]) -> None:
        for label, (a, b, c, d) in zip(labels, sets, strict=True):
            if b == c:
                var[label] = fuzz.trimf(var.universe, [a, b, d])
            else:
                var[label] = fuzz.trapmf(var.universe, [a, b, c, d])

    distance = ctrl.Antecedent(design.distance_universe_array(activation_distance), "distance")
    terms(distance, (DISTANCE_LABEL,), (design.distance_set(activation_distance),))
    bearing = ctrl.Antecedent(design.bearing_universe_array(), "bearing")
    terms(bearing, BEARING_LABELS, design.bearing_sets())
    output = ctrl.Consequent(design.output_universe_array(), "dw", defuzzify_method="centroid")
    terms(output, OUTPUT_LABELS, design.output_sets())
    return {"distance": distance, "bearing": bearing, "output": output, "ctrl": ctrl}


def build_skfuzzy_oac(
    design: FuzzyDesign | None = None, activation_distance: float = 0.4
) -> ControlSystem:
    """The OAC FLC (eq. 6, Table 1) built independently with ``skfuzzy.control``.

    Parameters
    ----------
    design : FuzzyDesign, optional
        Membership-function design; default ``FuzzyDesign()``.
    activation_distance : float
        d_kO [m].

    Returns
    -------
    skfuzzy.control.ControlSystem
        Antecedents ``distance`` [m] and ``bearing`` [rad], consequent ``dw``.
        Evaluate with :func:`evaluate_skfuzzy`.
    """
    design = FuzzyDesign() if design is None else design
    v = _skfuzzy_variables(design, activation_distance)
    ctrl, dist, bear, out = v["ctrl"], v["distance"], v["bearing"], v["output"]
    rules = [
        ctrl.Rule(dist[DISTANCE_LABEL] & bear[b], out[o], label=f"oac_{b}") for b, o in OAC_RULES
    ]
    return ctrl.ControlSystem(rules)


def build_skfuzzy_vac(
    design: FuzzyDesign | None = None, activation_distance: float = 0.6
) -> ControlSystem:
    """The VAC FLC (eq. 7, Table 2 as printed) built independently with ``skfuzzy.control``.

    Parameters
    ----------
    design : FuzzyDesign, optional
        Membership-function design; default ``FuzzyDesign()``.
    activation_distance : float
        d_kV [m].

    Returns
    -------
    skfuzzy.control.ControlSystem
        Antecedents ``distance`` [m], ``bearing`` [rad] and ``closing_velocity``
        [m/s], consequent ``dw``. Evaluate with :func:`evaluate_skfuzzy`.
    """
    design = FuzzyDesign() if design is None else design
    v = _skfuzzy_variables(design, activation_distance)
    ctrl, dist, bear, out = v["ctrl"], v["distance"], v["bearing"], v["output"]
    import skfuzzy as fuzz

    vel = ctrl.Antecedent(design.velocity_universe_array(), "closing_velocity")
    for label, (a, b, c, d) in zip(VELOCITY_LABELS, design.velocity_sets(), strict=True):
        vel[label] = fuzz.trapmf(vel.universe, [a, b, c, d])
    rules = [
        ctrl.Rule(dist[DISTANCE_LABEL] & bear[b] & vel[s], out[o], label=f"vac_{s}_{b}")
        for s, b, o in VAC_RULES
    ]
    return ctrl.ControlSystem(rules)


def evaluate_skfuzzy(
    system: ControlSystem,
    distance: ArrayLike,
    bearing: ArrayLike,
    closing_velocity: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Reference dw' from ``ControlSystemSimulation.compute()``, one input at a time.

    Parameters
    ----------
    system : skfuzzy.control.ControlSystem
        From :func:`build_skfuzzy_oac` or :func:`build_skfuzzy_vac`.
    distance, bearing : array_like, shape (n,)
        Gap [m] and bearing [rad].
    closing_velocity : array_like, shape (n,), optional
        v_TV [m/s]; required for the VAC.

    Returns
    -------
    ndarray, shape (n,)
        dw'; 0.0 where no rule fires (skfuzzy then yields no output).
        Out-of-universe inputs are clipped (``clip_to_bounds=True``), so two
        inputs that clip to the same values hit skfuzzy's result cache.
    """
    from skfuzzy import control as ctrl

    sim = ctrl.ControlSystemSimulation(system, clip_to_bounds=True)
    d = np.asarray(distance, dtype=float).ravel()
    a = np.asarray(bearing, dtype=float).ravel()
    v = None if closing_velocity is None else np.asarray(closing_velocity, dtype=float).ravel()
    out = np.zeros(d.size)
    for i in range(d.size):
        # With its cache on (the default), skfuzzy returns early for an input it has
        # seen and leaves ``sim.output`` untouched, so an input with no output would
        # report the previous input's value: start every run from an empty output.
        sim.output = {}
        sim.input["distance"] = float(d[i])
        sim.input["bearing"] = float(a[i])
        if v is not None:
            sim.input["closing_velocity"] = float(v[i])
        sim.compute()
        out[i] = sim.output.get("dw", 0.0)
    return out


def random_inputs(
    rng: np.random.Generator, n: int, activation_distance: float, design: FuzzyDesign
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Random (gap [m], bearing [rad], closing velocity [m/s]) covering the universes.

    A little beyond every universe end (to exercise clipping), with most gaps
    inside (lower, d_k) so that rules fire.
    """
    lo, hi = design.distance_universe
    v_lo, v_hi = design.velocity_universe
    firing = rng.uniform(lo - 0.1, activation_distance, n)
    anywhere = rng.uniform(lo - 0.2, hi + 0.2, n)
    distance = np.where(rng.random(n) < 0.8, firing, anywhere)
    bearing = rng.uniform(-math.pi - 0.2, math.pi + 0.2, n)
    velocity = rng.uniform(v_lo - 0.5, v_hi + 0.5, n)
    return distance, bearing, velocity


