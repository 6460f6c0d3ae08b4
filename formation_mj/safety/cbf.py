r"""Control-barrier-function (CBF) safety filter for differential-drive fleets.

One quadratic program per control step for all robots: the wheel commands
closest to the controllers' (nominal) commands that keep every robot pair and
every robot–obstacle pair outside a safety distance, within the wheel limits.
Plain arrays only (poses, commands, wheel speeds); no mujoco, no simulation
loop.

Model (point-offset unicycle)
-----------------------------
Robot i has pose (x_i, y_i, φ_i), wheel radius r_i, half track b_i and wheel
speeds u_i = (ω_L, ω_R) [rad/s]; v = r(ω_L+ω_R)/2, ω = r(ω_R−ω_L)/(2b)
(eq. 1 of Ćosić et al. 2013). The point l ahead of the axle,

.. math:: p_i = (x_i + l\cos φ_i,\; y_i + l\sin φ_i),

moves as ṗ_i = J_i(φ_i) u_i with

.. math::
   J_i = \begin{bmatrix}\cos φ & -l\sin φ\\ \sin φ & l\cos φ\end{bmatrix}
         \begin{bmatrix} r/2 & r/2\\ -r/(2b) & r/(2b)\end{bmatrix},

which is invertible for l > 0, so a barrier on p has full authority over
both wheels: the filter can steer a robot round another instead of only
braking it (the unicycle barrier certificates of the Robotarium: Wilson et
al., IEEE Control Systems Magazine 40(1), 2020; Glotfelter, Cortés and
Egerstedt, IEEE L-CSS 1(2), 2017; CBF-QPs: Ames et al., IEEE TAC 62(8), 2017
and ECC 2019).

Barriers
--------
Robot–robot, h_ij = |p_i − p_j|² − D_ij², D_ij = R_i + R_j + 2l + d_s;
robot–obstacle, h_io = |p_i − c_o|² − D_io², D_io = R_i + l + r_o + d_s
(R the bumper radius, d_s the safety distance). Since |c_i − p_i| = l,
|c_i − c_j| ≥ |p_i − p_j| − 2l, so h_ij ≥ 0 keeps the bumper gap ≥ d_s for
every pair of headings. 2l is the smallest constant that does (two robots
whose points face each other), so this is the exact bound with a constant D;
with l = 0.05 m it costs 0.1 m of spacing, well inside the formations'
0.8 m. ḣ_ij = 2(p_i − p_j)ᵀ(J_i u_i − J_j u_j) is linear in the wheel
speeds; each row is divided by 2|p_i − p_j| (a closing speed in m/s), which
makes the slack penalty mean the same for every pair.

Actuators (``order``)
---------------------
The wheels reach a command at a finite rate (MuJoCo velocity actuators with
a torque limit: 84.9 rad/s² for the shipped robot,
:func:`formation_mj.world.scene.wheel_accel_max`), so a filter that only constrains the
*commanded* speed lets robots overshoot their barriers at high γ. Two
answers, used together by default:

* ``order = 2``: an exponential (second-order) CBF (Nguyen & Sreenath, ACC
  2016; Xiao & Belta, CDC 2019) on the *actual* wheel speeds ω:
  ḧ + (γ₁+γ₂)ḣ + γ₁γ₂h ≥ 0, discretised over one control period T with
  ḧ ≈ (ḣ(u) − ḣ(ω))/T:

  .. math:: ḣ(u) \ge ḣ(ω)\,(1 - (γ_1+γ_2)T) - γ_1γ_2 T\,h.

  The row's coefficients are those of ḣ(u); only the bound changes. The
  robots begin to brake while the barrier is still positive, at a rate the
  actuators can follow (``order = 1`` gives the classic ḣ(u) ≥ −γ₁h).
* ``wheel_accel_max``: inside the QP each wheel is also boxed to what it can
  reach within one period, |u − ω| ≤ a_max T, so the QP picks corrections
  the wheels can deliver, and a demand beyond them shows as slack instead of
  as a silent overshoot.

Who yields
----------
The cost is Σ_i w_i‖u_i − u_nom,i‖². The leader (robot 0) follows a
time-driven reference that the followers' references are built from, so it
gets ``leader_weight`` (default 100): the followers take ≈ 99 % of a shared
correction, the leader still moves if the followers alone cannot (it is not
exempt, so an infeasible follower never pushes the leader into a robot).
With equal weights the followers push the leader off its reference: on the
library's ``paper-noise`` (MuJoCo, seeds 0-9, ``clip`` saturation) the goal
was reached in 1 run of 10, against 10 of 10 with weight 100 (docs/safety.md).

Slack, pairs, decomposition
---------------------------
Every barrier row k has a slack s_k ≥ 0 with cost ρ₁ s_k + ½ρ₂ s_k²
(``slack_penalty``, ``slack_quadratic``): an exact penalty (the slack stays 0
whenever the rows can hold and their multipliers are below ρ₁), and the QP
is always feasible (a robot started inside the safety distance
gets the smallest violation, flagged in :class:`FilterInfo`). Pairs come
from a uniform-grid query (footprint gap < ``range_m``), so the work grows
with the pairs in range. A row that no command in the per-robot hull of
{accel box, nominal} can violate is dropped (exactly redundant); the rows
left form connected components of robots; a component whose nominal
commands satisfy all its rows keeps them exactly, the others go into one QP.
In the common case no row is violated and no solver is called.

Solvers
-------
``solver = "gi"`` (default): each component's QP is built densely and solved
exactly in numba by the Goldfarb–Idnani dual active-set method
(:func:`gi_solve`), the hard QP first and the slack QP only when the hard
one is infeasible. It starts from the nominal command (the unconstrained
minimiser), so the few active rows are found in a few iterations; there is
no warm start to carry. Measured by ``formation-mj bench`` (``safety.solvers``,
the filter's time per step that needed a QP, on this project's 2-core
machine): 130 µs with it on the library's ``crossing-mirror`` against 480 µs
(proxsuite, the fastest external one), 839 (proxsuite sparse), 1 542
(Clarabel) and 1 783 µs (OSQP) called from Python on the same QPs; 150 µs
against 984-2 158 µs on a 30-robot grid (docs/safety.md). A component above
``gi_max_vars`` variables goes to ``large_solver`` (Clarabel, which gave the
lowest filter time on the 100-robot grid). OSQP (ADMM) needs eps ≤ 1e-10 to
agree to 1e-6 with the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numba import njit

from formation_mj.safety.qp import gi_solve, make_solver
from formation_mj.world.geometry import bucket

SOLVERS = ("gi", "proxsuite", "osqp", "clarabel", "proxsuite-sparse")
_GI_STATUS = ("solved", "infeasible", "max_iter", "too large")
_PAIR_MODES = ("all", "robots", "obstacles")


@dataclass(frozen=True)
class CbfParams:
    """Parameters of :class:`CbfFilter` (units in brackets).

    Attributes
    ----------
    safety_distance : margin beyond the two footprints [m].
    gamma : first barrier gain γ₁ [1/s] (ḣ ≥ −γ₁h for ``order = 1``).
    gamma2 : second pole γ₂ [1/s] of the exponential CBF (``order = 2``).
    order : 1 (classic, on the commanded speed) or 2 (exponential CBF on the
        actual wheel speeds, see the module docstring).
    projection_distance : l, the point ahead of the axle [m] (> 0).
    pairs : ``"all"``, ``"robots"`` (robot–robot only) or ``"obstacles"``.
    range_m : only pairs whose footprint gap is below this enter [m].
    wheel_accel_max : a_max [rad/s²] of the per-period box |u − ω| ≤ a_max T
        inside the QP; ``"model"`` (the default): each robot's own, given to
        :class:`CbfFilter` (the scenario filter passes the compiled model's,
        :func:`formation_mj.world.scene.wheel_accel_max`); None for no box.
    leader_weight : cost weight of robot 0 (followers: 1).
    weights : per-robot cost weights overriding ``leader_weight`` (length n).
    slack_penalty : ρ₁, linear (exact-penalty) cost of slack [(rad/s)² per m/s].
    slack_quadratic : ρ₂, quadratic cost of slack [(rad/s)² per (m/s)²].
    solver : one of :data:`SOLVERS`; ``"gi"``: the numba Goldfarb–Idnani
        dual active-set method (:func:`gi_solve`, exact), one QP per connected
        component, while every component has at most ``gi_max_vars``
        variables (wheels + rows); else the whole QP goes to ``large_solver``.
        It solves the hard QP (no slack) first and the penalised one only when
        that is infeasible: the same answer whenever the rows' multipliers are
        below ρ₁ (exact penalty).
    eps : solver tolerance.
    active_tol : a row within this of its bound counts as active [m/s].
    """

    safety_distance: float = 0.03
    gamma: float = 8.0
    gamma2: float = 8.0
    order: int = 2
    projection_distance: float = 0.05
    pairs: str = "all"
    range_m: float = 1.5
    wheel_accel_max: float | str | None = "model"
    leader_weight: float = 100.0
    weights: tuple[float, ...] | None = None
    slack_penalty: float = 1e6
    slack_quadratic: float = 1e4
    solver: str = "gi"
    gi_max_vars: int = 120
    large_solver: str = "clarabel"
    eps: float = 1e-9
    active_tol: float = 1e-6

    def __post_init__(self) -> None:
        if self.pairs not in _PAIR_MODES:
            raise ValueError(f"pairs must be one of {_PAIR_MODES}, got {self.pairs!r}")
        if self.solver not in SOLVERS or self.large_solver not in SOLVERS[1:]:
            raise ValueError(f"solver must be one of {SOLVERS} (large_solver not 'gi'), "
                             f"got {self.solver!r} / {self.large_solver!r}")
        if self.order not in (1, 2):
            raise ValueError(f"order must be 1 or 2, got {self.order!r}")
        if not self.projection_distance > 0.0:
            raise ValueError("projection_distance must be > 0")
        for name in ("gamma", "gamma2", "slack_penalty", "slack_quadratic", "range_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0")
        if self.safety_distance < 0.0:
            raise ValueError("safety_distance must be >= 0")
        a = self.wheel_accel_max
        if not (a is None or a == "model" or (isinstance(a, float | int) and a > 0.0)):
            raise ValueError(f"wheel_accel_max must be > 0, 'model' or None, got {a!r}")


@dataclass
class FilterInfo:
    """What one :meth:`CbfFilter.filter` call did (arrays reused between calls).

    Attributes
    ----------
    rows_in_range : barrier rows from the pair query (footprint gap < range).
    rows_qp : rows that went into the QP (0: no solver call).
    robots_qp : robots whose commands were QP variables.
    active : rows at their bound after the solve (within ``active_tol``).
    infeasible : a slack was used (the barrier rows could not all hold).
    max_slack : largest row violation of the returned command [m/s].
    min_h : smallest barrier value h over the rows in range [m²] (< 0: inside).
    status : ``"nominal"`` (no solve), else the solver's status string.
    external : the QP went to an external solver (``solver`` not ``"gi"``, or a
        component too large for it).
    iterations : solver iterations (0 without a solve).
    solve_us : wall time of the solver call [µs] (0 without a solve).
    components : independent QPs solved by ``"gi"``; largest : variables of
        the largest (wheels + rows).
    delta : (n,) ‖u_i − u_nom,i‖ [rad/s] per robot.
    active_per_robot : (n,) active rows touching each robot.
    """

    rows_in_range: int = 0
    rows_qp: int = 0
    robots_qp: int = 0
    active: int = 0
    infeasible: bool = False
    max_slack: float = 0.0
    min_h: float = np.inf
    status: str = "nominal"
    external: bool = False
    iterations: int = 0
    solve_us: float = 0.0
    components: int = 0
    largest: int = 0
    delta: np.ndarray = field(default_factory=lambda: np.zeros(0))
    active_per_robot: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


# -- kinematics and barriers ----------------------------------------------------------------


@njit(cache=True)
def point_jacobian(phi: float, r: float, b: float, ell: float) -> tuple[float, float, float, float]:
    """J(φ) of ṗ = J u, u = (ω_L, ω_R): (J_xL, J_xR, J_yL, J_yR) [m/rad]."""
    c, s = np.cos(phi), np.sin(phi)
    a = 0.5 * r
    k = ell * r / (2.0 * b)
    return a * c + k * s, a * c - k * s, a * s - k * c, a * s + k * c


@njit(cache=True, inline="always")
def _push(out, cnt, i, j):
    """Write pair (i, j) at row cnt if there is room; the count goes on regardless."""
    if cnt < out.shape[0]:
        out[cnt, 0] = i
        out[cnt, 1] = j
    return cnt + 1


@njit(cache=True)
def _robot_pairs(x, y, fp, gap_max, brute, out):
    """Robot pairs (i < j) whose footprint gap is below gap_max; returns their count.

    Writes at most out.shape[0] pairs; a larger count means "grow and call again".
    """
    n = x.size
    cnt = 0
    if brute or n < 2:
        for i in range(n):
            for j in range(i + 1, n):
                if np.hypot(x[i] - x[j], y[i] - y[j]) - fp[i] - fp[j] < gap_max:
                    cnt = _push(out, cnt, i, j)
        return cnt
    cell = gap_max + 2.0 * fp.max()
    x0, y0, nx, ny, start, items = bucket(x, y, cell)
    for i in range(n):
        ci = int((x[i] - x0) / cell)
        cj = int((y[i] - y0) / cell)
        for a in range(max(ci - 1, 0), min(ci + 1, nx - 1) + 1):
            for b in range(max(cj - 1, 0), min(cj + 1, ny - 1) + 1):
                c = a * ny + b
                for t in range(start[c], start[c + 1]):
                    j = items[t]
                    if j <= i:
                        continue
                    if np.hypot(x[i] - x[j], y[i] - y[j]) - fp[i] - fp[j] < gap_max:
                        cnt = _push(out, cnt, i, j)
    return cnt


@njit(cache=True)
def _obstacle_pairs(x, y, fp, ox, oy, orad, gap_max, brute, gx0, gy0, cell, nx, ny,
                    start, items, out):
    """(robot, obstacle) pairs whose footprint gap is below gap_max; returns their count."""
    n = x.size
    m = ox.size
    cnt = 0
    for i in range(n):
        if brute:
            for o in range(m):
                if np.hypot(x[i] - ox[o], y[i] - oy[o]) - fp[i] - orad[o] < gap_max:
                    cnt = _push(out, cnt, i, o)
            continue
        fi = min(max((x[i] - gx0) / cell, -1e9), 1e9)
        fj = min(max((y[i] - gy0) / cell, -1e9), 1e9)
        ci, cj = int(np.floor(fi)), int(np.floor(fj))
        for a in range(max(ci - 1, 0), min(ci + 1, nx - 1) + 1):
            for b in range(max(cj - 1, 0), min(cj + 1, ny - 1) + 1):
                c = a * ny + b
                for t in range(start[c], start[c + 1]):
                    o = items[t]
                    if np.hypot(x[i] - ox[o], y[i] - oy[o]) - fp[i] - orad[o] < gap_max:
                        cnt = _push(out, cnt, i, o)
    return cnt


@njit(cache=True, inline="always")
def _condition(k, h, dist, hd_n, order, g1, g2, T, hval, hdot, rhs):
    """Row k's barrier h [m²], ḣ [m²/s] and right-hand side [m/s]: ḣ >= −γ₁h (order 1)
    or the discrete second-order condition (module docstring), divided by 2|Δp|."""
    hval[k] = h
    hdot[k] = 2.0 * dist * hd_n
    if order == 1:
        rhs[k] = -g1 * h / (2.0 * dist)
    else:
        rhs[k] = hd_n * (1.0 - (g1 + g2) * T) - g1 * g2 * T * h / (2.0 * dist)


@njit(cache=True)
def barrier_rows(pose, wheels, r, b, fp, ell, ds, g1, g2, T, order, rpairs, nr, opairs, no,
                 ocx, ocy, orad, ri, rj, coef, rhs, hval, hdot):
    """Barrier rows ``coef·(u_i, u_j) >= rhs`` for nr robot pairs and no obstacle pairs.

    Row k: robots ri[k], rj[k] (-1 for an obstacle row); coef[k] = (a_iL, a_iR,
    a_jL, a_jR) [m/rad], the gradient of ḣ/(2|Δp|) in the wheel speeds; rhs[k]
    [m/s]; hval[k] = h [m²]; hdot[k] = ḣ at the actual wheel speeds [m²/s].
    Returns the number of rows (nr + no).
    """
    k = 0
    for t in range(nr):
        i, j = rpairs[t, 0], rpairs[t, 1]
        ci, si = np.cos(pose[i, 2]), np.sin(pose[i, 2])
        cj, sj = np.cos(pose[j, 2]), np.sin(pose[j, 2])
        dx = pose[i, 0] + ell * ci - pose[j, 0] - ell * cj
        dy = pose[i, 1] + ell * si - pose[j, 1] - ell * sj
        dist = max(np.hypot(dx, dy), 1e-9)
        nx, ny = dx / dist, dy / dist
        d = fp[i] + fp[j] + 2.0 * ell + ds
        h = dist * dist - d * d
        axl, axr, ayl, ayr = point_jacobian(pose[i, 2], r[i], b[i], ell)
        bxl, bxr, byl, byr = point_jacobian(pose[j, 2], r[j], b[j], ell)
        ri[k], rj[k] = i, j
        coef[k, 0] = nx * axl + ny * ayl
        coef[k, 1] = nx * axr + ny * ayr
        coef[k, 2] = -(nx * bxl + ny * byl)
        coef[k, 3] = -(nx * bxr + ny * byr)
        hd_n = (coef[k, 0] * wheels[i, 0] + coef[k, 1] * wheels[i, 1]
                + coef[k, 2] * wheels[j, 0] + coef[k, 3] * wheels[j, 1])
        _condition(k, h, dist, hd_n, order, g1, g2, T, hval, hdot, rhs)
        k += 1
    for t in range(no):
        i, o = opairs[t, 0], opairs[t, 1]
        ci, si = np.cos(pose[i, 2]), np.sin(pose[i, 2])
        dx = pose[i, 0] + ell * ci - ocx[o]
        dy = pose[i, 1] + ell * si - ocy[o]
        dist = max(np.hypot(dx, dy), 1e-9)
        nx, ny = dx / dist, dy / dist
        d = fp[i] + ell + orad[o] + ds
        h = dist * dist - d * d
        axl, axr, ayl, ayr = point_jacobian(pose[i, 2], r[i], b[i], ell)
        ri[k], rj[k] = i, -1
        coef[k, 0] = nx * axl + ny * ayl
        coef[k, 1] = nx * axr + ny * ayr
        coef[k, 2] = 0.0
        coef[k, 3] = 0.0
        hd_n = coef[k, 0] * wheels[i, 0] + coef[k, 1] * wheels[i, 1]
        _condition(k, h, dist, hd_n, order, g1, g2, T, hval, hdot, rhs)
        k += 1
    return k


@njit(cache=True)
def _row_min(coef, k, i, j, lo, hi):
    """min of coef[k]·(u_i, u_j) over the boxes lo ≤ u ≤ hi (exact, per coordinate)."""
    s = 0.0
    for w in range(2):
        a = coef[k, w]
        s += min(a * lo[i, w], a * hi[i, w])
        if j >= 0:
            a = coef[k, 2 + w]
            s += min(a * lo[j, w], a * hi[j, w])
    return s


@njit(cache=True)
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def select_qp(m, ri, rj, coef, rhs, nominal, wheels, wmax, accel_dt, lo, hi, keep, var_of,
              robots, comp, out):
    """Decide what goes into the QP.

    Sets the QP box lo/hi (n, 2) (velocity limits ∩ the accel box), marks the
    rows kept (keep[k] = 1), maps QP robots to variable blocks (var_of[i] = q,
    variables 2q, 2q+1; -1 outside), lists them in ``robots`` and gives each its
    connected component (comp[i], a robot index; the QP is separable over them);
    out = nominal (the QP then overwrites its robots). Returns
    (number of QP robots, number of QP rows, number of rows the nominal violates).
    """
    n = nominal.shape[0]
    for i in range(n):
        out[i, 0] = nominal[i, 0]
        out[i, 1] = nominal[i, 1]
    # QP box and the redundancy hull (box ∪ nominal).
    hlo = np.empty((n, 2))
    hhi = np.empty((n, 2))
    for i in range(n):
        for w in range(2):
            a, z = -wmax[i], wmax[i]
            if accel_dt[i] < np.inf:
                a = max(a, wheels[i, w] - accel_dt[i])
                z = min(z, wheels[i, w] + accel_dt[i])
                if a > z:  # actual speed beyond the limit: the nearest limit
                    a = z = min(max(wheels[i, w], -wmax[i]), wmax[i])
            lo[i, w], hi[i, w] = a, z
            hlo[i, w] = min(a, nominal[i, w])
            hhi[i, w] = max(z, nominal[i, w])
    parent = np.arange(n)
    violated_any = np.zeros(n, np.bool_)
    nviol = 0
    for k in range(m):
        i, j = ri[k], rj[k]
        keep[k] = 0
        if _row_min(coef, k, i, j, hlo, hhi) >= rhs[k]:
            continue  # no command in the hull can violate it
        keep[k] = 1
        if j >= 0:
            a, z = _find(parent, i), _find(parent, j)
            if a != z:
                parent[max(a, z)] = min(a, z)
        val = coef[k, 0] * nominal[i, 0] + coef[k, 1] * nominal[i, 1]
        if j >= 0:
            val += coef[k, 2] * nominal[j, 0] + coef[k, 3] * nominal[j, 1]
        if val < rhs[k]:
            nviol += 1
            violated_any[i] = True
            if j >= 0:
                violated_any[j] = True
    # A component goes in if any of its robots is in a violated row.
    comp_bad = np.zeros(n, np.bool_)
    for i in range(n):
        if violated_any[i]:
            comp_bad[_find(parent, i)] = True
    in_rows = np.zeros(n, np.bool_)
    for k in range(m):
        if keep[k]:
            in_rows[ri[k]] = True
            if rj[k] >= 0:
                in_rows[rj[k]] = True
    nq = 0
    for i in range(n):
        var_of[i] = -1
        comp[i] = _find(parent, i)
        if in_rows[i] and comp_bad[comp[i]]:
            var_of[i] = nq
            robots[nq] = i
            nq += 1
    mq = 0
    for k in range(m):
        if keep[k] and var_of[ri[k]] < 0:
            keep[k] = 0
        if keep[k]:
            mq += 1
    return nq, mq, nviol


@njit(cache=True)
def qp_arrays(m, ri, rj, coef, rhs, keep, var_of, nq, mq, G_rows, G_cols, G_vals, b):
    """The QP rows G u ≥ b in COO form over the 2·nq wheel variables; returns nnz."""
    t = 0
    q = 0
    for k in range(m):
        if not keep[k]:
            continue
        i, j = ri[k], rj[k]
        for w in range(2):
            G_rows[t] = q
            G_cols[t] = 2 * var_of[i] + w
            G_vals[t] = coef[k, w]
            t += 1
        if j >= 0:
            for w in range(2):
                G_rows[t] = q
                G_cols[t] = 2 * var_of[j] + w
                G_vals[t] = coef[k, 2 + w]
                t += 1
        b[q] = rhs[k]
        q += 1
    return t


@njit(cache=True)
def row_report(m, ri, rj, coef, rhs, hval, u, nominal, tol, active_per_robot, delta, last):
    """Check u (n, 2) on all m rows: (max violation [m/s], active rows, min h [m²]).

    Also counts the active rows per robot, writes delta[i] = ‖u_i − u_nom,i‖
    [rad/s] and copies u into last.
    """
    worst = 0.0
    act = 0
    min_h = np.inf
    active_per_robot[:] = 0
    for k in range(m):
        i, j = ri[k], rj[k]
        val = coef[k, 0] * u[i, 0] + coef[k, 1] * u[i, 1]
        if j >= 0:
            val += coef[k, 2] * u[j, 0] + coef[k, 3] * u[j, 1]
        gap = val - rhs[k]
        if -gap > worst:
            worst = -gap
        if hval[k] < min_h:
            min_h = hval[k]
        if gap <= tol:
            act += 1
            active_per_robot[i] += 1
            if j >= 0:
                active_per_robot[j] += 1
    for i in range(u.shape[0]):
        delta[i] = np.hypot(u[i, 0] - nominal[i, 0], u[i, 1] - nominal[i, 1])
        last[i, 0] = u[i, 0]
        last[i, 1] = u[i, 1]
    return worst, act, min_h


# -- exact small QPs in numba: Goldfarb-Idnani ------------------------------------------------


@njit(cache=True)
def dense_qp(crows, crob, loc, ri, rj, coef, rhs, w, nominal, lo, hi, rho1, rho2, slack,
             max_iter, out):
    """The QP of one component (rows ``crows``, robots ``crob``, loc[i] their
    position in crob) built densely and solved with :func:`gi_solve`.

    ``slack = False``: the hard QP (rows without slack; status 1 when the rows
    cannot all hold); ``True``: the penalised QP of :class:`CbfFilter`. Writes
    the robots' commands into out on success; returns (status, iterations).
    """
    nq = crob.size
    mq = crows.size
    nv = 2 * nq
    ns = mq if slack else 0
    nz = nv + ns
    Hd = np.empty(nz)
    g = np.empty(nz)
    for a in range(nq):
        i = crob[a]
        for w_ in range(2):
            Hd[2 * a + w_] = w[i]
            g[2 * a + w_] = -w[i] * nominal[i, w_]
    for k in range(ns):
        Hd[nv + k] = rho2
        g[nv + k] = rho1
    mc = mq + 2 * nv + ns
    A = np.zeros((mc, nz))
    bb = np.empty(mc)
    for q in range(mq):
        k = crows[q]
        i, j = ri[k], rj[k]
        A[q, 2 * loc[i]] = coef[k, 0]
        A[q, 2 * loc[i] + 1] = coef[k, 1]
        if j >= 0:
            A[q, 2 * loc[j]] = coef[k, 2]
            A[q, 2 * loc[j] + 1] = coef[k, 3]
        if slack:
            A[q, nv + q] = 1.0
        bb[q] = rhs[k]
    for a in range(nq):
        i = crob[a]
        for w_ in range(2):
            c = 2 * a + w_
            A[mq + 2 * c, c] = 1.0
            bb[mq + 2 * c] = lo[i, w_]
            A[mq + 2 * c + 1, c] = -1.0
            bb[mq + 2 * c + 1] = -hi[i, w_]
    for k in range(ns):
        A[mq + 2 * nv + k, nv + k] = 1.0
        bb[mq + 2 * nv + k] = 0.0
    x = np.empty(nz)
    mult = np.empty(mc)
    status, it = gi_solve(Hd, g, A, bb, max_iter, x, mult)
    if status == 0:
        for a in range(nq):
            i = crob[a]
            for w_ in range(2):
                out[i, w_] = min(max(x[2 * a + w_], lo[i, w_]), hi[i, w_])
    return status, it


@njit(cache=True)
def gi_components(m, ri, keep, var_of, robots, nq, comp, rj, coef, rhs, w, nominal, lo, hi,
                  rho1, rho2, max_vars, out):
    """Solve the QP component by component with :func:`dense_qp`.

    Per component the hard QP first (fewer, cheaper iterations), the penalised
    one only when its rows cannot all hold. Returns (status, iterations,
    components, largest component's variables); status 3 = a component has
    more than max_vars variables (nothing written: use another solver).
    """
    n = nominal.shape[0]
    # rows per component root
    count = np.zeros(n, np.int64)
    for k in range(m):
        if keep[k]:
            count[comp[ri[k]]] += 1
    biggest = 0
    for a in range(nq):
        c = comp[robots[a]]
        nrob = 0
        for b_ in range(nq):
            if comp[robots[b_]] == c:
                nrob += 1
        biggest = max(biggest, 2 * nrob + count[c])
    if biggest > max_vars:
        return 3, 0, 0, biggest
    loc = np.full(n, -1, np.int64)
    done = np.zeros(n, np.bool_)
    status, iters, ncomp = 0, 0, 0
    for a in range(nq):
        c = comp[robots[a]]
        if done[c]:
            continue
        done[c] = True
        ncomp += 1
        crob = np.empty(nq, np.int64)
        nr = 0
        for b_ in range(nq):
            i = robots[b_]
            if comp[i] == c:
                loc[i] = nr
                crob[nr] = i
                nr += 1
        crows = np.empty(count[c], np.int64)
        q = 0
        for k in range(m):
            if keep[k] and comp[ri[k]] == c:
                crows[q] = k
                q += 1
        cap = 50 * (2 * nr + 3 * q) + 100
        st, it = dense_qp(crows, crob[:nr], loc, ri, rj, coef, rhs, w, nominal, lo, hi,
                          rho1, rho2, False, cap, out)
        iters += it
        if st == 1:
            st, it = dense_qp(crows, crob[:nr], loc, ri, rj, coef, rhs, w, nominal, lo, hi,
                              rho1, rho2, True, cap, out)
            iters += it
        status = max(status, st)
    return status, iters, ncomp, biggest


# -- solvers ---------------------------------------------------------------------------------
#
# The QP over z = (u, s), u the 2·nq wheel speeds, s one slack per row:
#   min ½ Σ w (u - u_nom)² + Σ (ρ₁ s + ½ ρ₂ s²)   s.t.  G u + s ≥ b,  lo ≤ u ≤ hi, s ≥ 0.


class CbfFilter:
    """CBF-QP safety filter for n differential-drive robots (robot 0 the leader).

    Parameters
    ----------
    params : CbfParams
    wheel_radius, half_track, footprint_radius, wheel_speed_max : (n,) arrays
        r [m], b [m], bumper radius R [m], wheel limit [rad/s] (as in
        :class:`formation_mj.world.geometry.FleetGeometry`).
    obstacle_centers : (m, 2) [m]; obstacle_radii : (m,) [m].
    control_period : T [s], the period between two :meth:`filter` calls.
    wheel_accel_max : (n,) per-robot a_max [rad/s²] of the accel box
        (``inf``: no box for that robot), used when ``params.wheel_accel_max``
        is ``"model"``; a number or None there wins for every robot.
    """

    def __init__(self, params: CbfParams, wheel_radius, half_track, footprint_radius,
                 wheel_speed_max, obstacle_centers, obstacle_radii,
                 control_period: float, wheel_accel_max=None) -> None:
        self.params = p = params
        self.r = np.ascontiguousarray(wheel_radius, dtype=float)
        self.n = n = self.r.size
        self.b = np.ascontiguousarray(half_track, dtype=float).reshape(n)
        self.fp = np.ascontiguousarray(footprint_radius, dtype=float).reshape(n)
        self.wmax = np.ascontiguousarray(wheel_speed_max, dtype=float).reshape(n)
        self.oc = np.ascontiguousarray(obstacle_centers, dtype=float).reshape(-1, 2)
        self.orad = np.ascontiguousarray(obstacle_radii, dtype=float).reshape(-1)
        self.ocx, self.ocy = self.oc[:, 0].copy(), self.oc[:, 1].copy()
        self.T = float(control_period)
        if not self.T > 0.0:
            raise ValueError("control_period must be > 0")
        if p.weights is not None:
            self.w = np.asarray(p.weights, dtype=float).reshape(n)
        else:
            self.w = np.ones(n)
            self.w[0] = p.leader_weight
        if p.wheel_accel_max != "model":
            a = np.inf if p.wheel_accel_max is None else float(p.wheel_accel_max)
            wheel_accel_max = np.full(n, a)
        elif wheel_accel_max is None:
            raise ValueError("wheel_accel_max = 'model' needs each robot's a_max "
                             "(the wheel_accel_max argument)")
        accel = np.asarray(wheel_accel_max, dtype=float).reshape(n)
        if np.any(np.isnan(accel)) or np.any(accel <= 0.0):
            raise ValueError("wheel_accel_max must be > 0 (inf: no box)")
        self.accel_dt = accel * self.T  # inf stays inf: no box
        self.use_robots = p.pairs in ("all", "robots")
        self.use_obstacles = p.pairs in ("all", "obstacles") and self.orad.size > 0
        self.brute_robots = n <= 24
        # Static obstacle grid: cell wide enough that the 3 x 3 cells round a robot's
        # cell hold every obstacle within range.
        m_o = self.orad.size
        self.brute_obstacles = m_o <= 24
        if m_o and not self.brute_obstacles:
            cell = p.range_m + self.fp.max() + self.orad.max()
            x0, y0, nx, ny, start, items = bucket(self.ocx, self.ocy, cell)
            self._ogrid = (float(x0), float(y0), float(cell), int(nx), int(ny), start, items)
        else:
            self._ogrid = (0.0, 0.0, 1.0, 1, 1, np.zeros(2, np.int64), np.zeros(0, np.int64))
        self._solver = None  # the external solver, imported on first use
        self._grow(max(16, 8 * n), max(16, 4 * n))
        self.lo = np.empty((n, 2))
        self.hi = np.empty((n, 2))
        self.var_of = np.empty(n, np.int64)
        self.qrobots = np.empty(n, np.int64)
        self.comp = np.empty(n, np.int64)
        self.last = np.zeros((n, 2))
        self.info = FilterInfo(delta=np.zeros(n), active_per_robot=np.zeros(n, np.int64))

    def _grow(self, cap_r: int, cap_o: int) -> None:
        self.rpairs = np.zeros((cap_r, 2), np.int64)
        self.opairs = np.zeros((cap_o, 2), np.int64)
        cap = cap_r + cap_o
        self.ri = np.empty(cap, np.int64)
        self.rj = np.empty(cap, np.int64)
        self.coef = np.empty((cap, 4))
        self.rhs = np.empty(cap)
        self.hval = np.empty(cap)
        self.hdot = np.empty(cap)
        self.keep = np.empty(cap, np.int64)
        self.G_rows = np.empty(4 * cap, np.int64)
        self.G_cols = np.empty(4 * cap, np.int64)
        self.G_vals = np.empty(4 * cap)
        self.bq = np.empty(cap)

    def rows(self, pose: np.ndarray, wheel_speeds: np.ndarray) -> int:
        """Pair query and barrier rows for this state; returns the row count.

        The rows are in ``self.ri, rj, coef, rhs, hval, hdot`` [:count] (see
        :func:`barrier_rows`).
        """
        p = self.params
        x = pose[:, 0].copy()
        y = pose[:, 1].copy()
        while True:
            nr = no = 0
            if self.use_robots:
                nr = _robot_pairs(x, y, self.fp, p.range_m, self.brute_robots, self.rpairs)
            if self.use_obstacles:
                gx0, gy0, cell, nx, ny, start, items = self._ogrid
                no = _obstacle_pairs(x, y, self.fp, self.ocx, self.ocy, self.orad, p.range_m,
                                     self.brute_obstacles, gx0, gy0, cell, nx, ny, start,
                                     items, self.opairs)
            if nr <= self.rpairs.shape[0] and no <= self.opairs.shape[0]:
                break
            self._grow(max(nr, self.rpairs.shape[0]) * 2, max(no, self.opairs.shape[0]) * 2)
        return barrier_rows(pose, wheel_speeds, self.r, self.b, self.fp,
                            p.projection_distance, p.safety_distance, p.gamma, p.gamma2,
                            self.T, p.order, self.rpairs, nr, self.opairs, no, self.ocx,
                            self.ocy, self.orad, self.ri, self.rj, self.coef, self.rhs,
                            self.hval, self.hdot)

    def _solve_external(self, m, nq, mq, nom, out, info) -> None:
        p = self.params
        nnz = qp_arrays(m, self.ri, self.rj, self.coef, self.rhs, self.keep, self.var_of,
                        nq, mq, self.G_rows, self.G_cols, self.G_vals, self.bq)
        G = sp.csc_matrix((self.G_vals[:nnz], (self.G_rows[:nnz], self.G_cols[:nnz])),
                          shape=(mq, 2 * nq))
        rob = self.qrobots[:nq]
        unom = nom[rob].reshape(-1)
        lo, hi = self.lo[rob].reshape(-1), self.hi[rob].reshape(-1)
        x0 = np.clip(self.last[rob].reshape(-1), lo, hi)  # warm start: last command
        if self._solver is None:
            p_ = self.params
            self._solver = make_solver(p_.large_solver if p_.solver == "gi" else p_.solver,
                                        p_.eps)
        t0 = time.perf_counter()
        u, status, iters = self._solver.solve(np.repeat(self.w[rob], 2), p.slack_penalty,
                                              p.slack_quadratic, unom, G, self.bq[:mq].copy(),
                                              lo, hi, x0)
        info.solve_us += (time.perf_counter() - t0) * 1e6
        if not np.all(np.isfinite(u)):
            u = np.clip(unom, lo, hi)  # solver failure: the nominal, boxed
            status = f"{status} (nominal used)"
        out[rob] = np.clip(u, lo, hi).reshape(nq, 2)  # the box holds exactly
        info.status, info.iterations = status, iters

    def filter(self, pose: np.ndarray, nominal: np.ndarray, wheel_speeds: np.ndarray,
               out: np.ndarray) -> FilterInfo:
        """Filtered wheel commands into ``out`` (n, 2) [rad/s].

        Parameters
        ----------
        pose : (n, 3) x, y [m], φ [rad] (as the controllers see them).
        nominal : (n, 2) the controllers' [left, right] commands [rad/s].
        wheel_speeds : (n, 2) the actual wheel speeds [rad/s].
        out : (n, 2) written; may be ``nominal`` itself.

        Returns
        -------
        FilterInfo (the same object every call; copy what you keep).
        """
        p = self.params
        info = self.info
        pose = np.ascontiguousarray(pose, dtype=float)
        wheel_speeds = np.ascontiguousarray(wheel_speeds, dtype=float)
        nom = np.ascontiguousarray(nominal, dtype=float)
        if np.may_share_memory(nom, out):
            nom = nom.copy()  # filtering in place: keep the nominal for the cost and delta
        m = self.rows(pose, wheel_speeds)
        nq, mq, _ = select_qp(m, self.ri, self.rj, self.coef, self.rhs, nom, wheel_speeds,
                              self.wmax, self.accel_dt, self.lo, self.hi, self.keep,
                              self.var_of, self.qrobots, self.comp, out)
        info.rows_in_range, info.rows_qp, info.robots_qp = m, mq, nq
        info.iterations = info.components = info.largest = 0
        info.solve_us = 0.0
        info.status = "nominal"
        info.external = False
        if mq:
            external = True
            if p.solver == "gi":
                t0 = time.perf_counter()
                status, iters, info.components, info.largest = gi_components(
                    m, self.ri, self.keep, self.var_of, self.qrobots, nq, self.comp, self.rj,
                    self.coef, self.rhs, self.w, nom, self.lo, self.hi, p.slack_penalty,
                    p.slack_quadratic, p.gi_max_vars, out)
                info.solve_us = (time.perf_counter() - t0) * 1e6
                info.status, info.iterations = _GI_STATUS[status], iters
                external = status != 0  # too large (3) or iteration limit (2)
            if external:
                self._solve_external(m, nq, mq, nom, out, info)
            info.external = external
        worst, act, info.min_h = row_report(m, self.ri, self.rj, self.coef, self.rhs, self.hval,
                                            out, nom, p.active_tol, info.active_per_robot,
                                            info.delta, self.last)
        info.max_slack = worst
        info.infeasible = worst > max(10.0 * p.active_tol, 1e-5)
        info.active = act if mq else 0
        if not mq:
            info.active_per_robot[:] = 0
        return info
