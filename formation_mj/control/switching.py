"""Formation switching: formation → convoy → formation (paper §5).

The paper's rule: "formation has to switch to convoy when any of the virtual
robots collide with obstacle". The virtual robot of follower i is its
formation slot (p_i, q_i) of eq. (2); it *collides* when its footprint comes
within ``margin`` of an obstacle.

``trigger = "paper"`` applies the rule literally: each step, the current
eq. (2) pose of every follower's formation slot on the realised leader path
is checked (a disc of the footprint plus ``margin``); the convoy forms on the
step one of them first overlaps an obstacle, and the formation returns once
every slot has been clear for ``hold_distance`` of leader travel.

**Choices** of the default ``trigger = "lookahead"`` (docs/paper-choices.md):

- *When.* A slot is checked where the follower is going to be: along the
  realised leader path between the follower's slot and the leader (the
  stretch the follower still has to drive, known exactly because eq. (2)
  follows the realised path), and along the planned path up to
  ``lookahead`` metres ahead of the virtual leader (so the convoy is formed
  before the passage). Both checks are O(followers × obstacles) per step.
- *Convoy shape.* Every q_i → 0 and p_i → rank_i · ``convoy_spacing``,
  rank by (p_i, index), so the followers line up on the leader's path.
- *Ramp.* (p, q) = (1-λ)(p_form, q_form) + λ(p_convoy, 0); λ moves by
  Δs/``ramp_distance`` per step of leader arc length Δs, so the desired
  trajectory never jumps and a slot never runs backwards faster than the
  leader drives.
- *Hysteresis.* Back to the formation once every follower's formation slot
  has been clear for ``hold_distance`` of leader travel beyond the point
  where the follower (at its formation or convoy p, whichever is larger)
  has passed the last collision, and the planned look-ahead is clear.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from formation_mj.control.references import LeaderPath, PathState, slot_pose_state
from formation_mj.world.geometry import GridTables, ObstacleIndex, nearest_by_gap, plain


@dataclass(frozen=True)
class SwitchState:
    """Output of :meth:`FormationSwitch.update`.

    Attributes
    ----------
    p, q : (nf,) current slot parameters [m].
    lam : blend λ ∈ [0, 1], 0 = formation, 1 = convoy.
    mode : "formation" or "convoy" (the target shape).
    switched : the target changed on this step.
    """

    p: np.ndarray
    q: np.ndarray
    lam: float
    mode: str
    switched: bool


def _blocked(points: np.ndarray, clearance: np.ndarray, index: ObstacleIndex) -> np.ndarray:
    """True where a point (..., 2) lies within clearance (...) of any obstacle."""
    shape = points.shape[:-1]
    flat = index.blocked(points.reshape(-1, 2), np.broadcast_to(clearance, shape).reshape(-1))
    return flat.reshape(shape)


class SwitchTables(NamedTuple):
    """What :func:`switch_update` reads and updates, named (:attr:`FormationSwitch.tables`).

    Attributes
    ----------
    p_form, q_form : (nf,) the formation shape [m].
    p_convoy : (nf,) the convoy's p [m] (q = 0).
    clear : (nf,) footprint + margin: a slot this close to an obstacle collides [m].
    reach : (nf,) max(p_form, p_convoy) [m].
    slot_reach : max |q| + clear [m]: no slot can be blocked while the leader
        is farther than this from every obstacle surface.
    obstacles : the obstacles' grid index.
    plan_s, plan_next : the planned path's arc lengths and, for each, the next
        arc length at which a formation slot is blocked [m].
    ramp, lookahead, hold : see :class:`formation_mj.scenario.params.SwitchingConfig` [m].
    enabled : switch at all.
    trigger : 0 ``"lookahead"``, 1 ``"paper"`` (module docstring).
    last_blocked : (nf,) leader arc length at each slot's last collision [m] (updated).
    state : (3,) [λ, target mode (0 formation, 1 convoy), previous arc length [m]]
        (updated).
    """

    p_form: np.ndarray
    q_form: np.ndarray
    p_convoy: np.ndarray
    clear: np.ndarray
    reach: np.ndarray
    slot_reach: float
    obstacles: GridTables
    plan_s: np.ndarray
    plan_next: np.ndarray
    ramp: float
    lookahead: float
    hold: float
    enabled: bool
    trigger: int
    last_blocked: np.ndarray
    state: np.ndarray


#: The ``[switching] trigger`` names, in the order of :attr:`SwitchTables.trigger`.
TRIGGERS: tuple[str, ...] = ("lookahead", "paper")


@njit(cache=True)
def switch_tables(t: tuple) -> SwitchTables:
    """:class:`SwitchTables` from its plain tuple (:func:`~formation_mj.world.geometry.plain`)."""
    return SwitchTables(t[0], t[1], t[2], t[3], t[4], t[5], GridTables(*t[6]), t[7], t[8],
                        t[9], t[10], t[11], t[12], t[13], t[14], t[15])


@njit(cache=True)
def _switch_update_plain(leader_x: float, leader_y: float, leader_phi: float, s: float,
                         sigma_ref: float, leader_clearance: float, sw: tuple, path: tuple,
                         p_out: np.ndarray, q_out: np.ndarray) -> bool:
    return switch_update(leader_x, leader_y, leader_phi, s, sigma_ref, leader_clearance,
                         switch_tables(sw), PathState(*path), p_out, q_out)


#: The slots of :attr:`SwitchTables.state`.
_LAM, _MODE, _S_PREV = 0, 1, 2


@njit(cache=True)
def blend(sw: SwitchTables) -> float:
    """The blend λ ∈ [0, 1] between the formation (0) and the convoy (1) shape."""
    return sw.state[_LAM]


@njit(cache=True)
def switch_update(leader_x: float, leader_y: float, leader_phi: float, s: float,
                  sigma_ref: float, leader_clearance: float, sw: SwitchTables,
                  path: PathState, p_out: np.ndarray, q_out: np.ndarray) -> bool:
    """One step of :meth:`FormationSwitch.update`; True if the target mode switched.

    The leader's pose (x, y [m], φ [rad]) and driven arc length s [m], the
    virtual leader's planned arc length ``sigma_ref`` [m], the realised path
    (the ``"paper"`` trigger places the virtual followers on it by eq. (2));
    ``sw.last_blocked`` and ``sw.state`` are updated in place; the slots
    (p, q) [m] are written to ``p_out``, ``q_out``. ``leader_clearance`` =
    -inf always checks the slots.
    """
    p_form, q_form, p_convoy, clear = sw.p_form, sw.q_form, sw.p_convoy, sw.clear
    reach, tables, plan_s, plan_next = sw.reach, sw.obstacles, sw.plan_s, sw.plan_next
    last_blocked, state = sw.last_blocked, sw.state
    switched = False
    nf = p_form.size
    if sw.enabled:
        paper = sw.trigger == 1
        if paper:  # §5 as printed: the virtual followers' eq. (2) poses now
            go = False
            for i in range(nf):
                x, y, _ = slot_pose_state(path, s, p_form[i], q_form[i])
                gap, _ = nearest_by_gap(tables, x, y)
                if gap < clear[i]:
                    last_blocked[i] = s
                    go = True
            may_return = not go
        else:  # where the followers are going to be (module docstring)
            if leader_clearance <= sw.slot_reach:
                n_x, n_y = np.sin(leader_phi), -np.cos(leader_phi)
                for i in range(nf):
                    gap, _ = nearest_by_gap(tables, leader_x + q_form[i] * n_x,
                                            leader_y + q_form[i] * n_y)
                    if gap < clear[i]:
                        last_blocked[i] = s
            m = plan_s.size
            ahead = False
            if m > 0:
                j = min(np.searchsorted(plan_s, sigma_ref, side="left"), m - 1)
                ahead = plan_next[j] <= sigma_ref + sw.lookahead
            go = ahead
            for i in range(nf):
                if last_blocked[i] >= s - p_form[i]:
                    go = True
            may_return = not ahead
        if state[_MODE] == 0.0 and go:
            state[_MODE], switched = 1.0, True
        elif state[_MODE] == 1.0 and may_return:
            clear_all = True
            for i in range(nf):
                passed = s - sw.hold if paper else s - reach[i] - sw.hold
                if not last_blocked[i] < passed:
                    clear_all = False
            if clear_all:
                state[_MODE], switched = 0.0, True
        step = max(s - state[_S_PREV], 0.0) / sw.ramp
        target = state[_MODE]
        lam = state[_LAM]
        state[_LAM] = min(lam + step, target) if target > lam else max(lam - step, target)
    state[_S_PREV] = s
    lam = state[_LAM]
    for i in range(nf):
        p_out[i] = (1.0 - lam) * p_form[i] + lam * p_convoy[i]
        q_out[i] = (1.0 - lam) * q_form[i]
    return switched


class FormationSwitch:
    """Formation/convoy switching for the followers.

    Parameters
    ----------
    p, q : (nf,) formation shape [m].
    footprint : (nf,) followers' footprint radii [m].
    centres, radii : obstacles [m].
    convoy_spacing, ramp_distance, margin, lookahead, hold_distance : see
        :class:`formation_mj.scenario.params.SwitchingConfig` [m].
    plan_s, plan_xy, plan_heading : the planned leader path sampled in arc
        length (k,), (k, 2), (k,) [m, m, rad].
    enabled : if False the formation is kept whatever happens.
    trigger : ``"lookahead"`` or ``"paper"`` (module docstring).
    """

    def __init__(self, p: np.ndarray, q: np.ndarray, footprint: np.ndarray,
                 centres: np.ndarray, radii: np.ndarray, convoy_spacing: float,
                 ramp_distance: float, margin: float, lookahead: float,
                 hold_distance: float, plan_s: np.ndarray, plan_xy: np.ndarray,
                 plan_heading: np.ndarray, enabled: bool = True,
                 trigger: str = "lookahead") -> None:
        if trigger not in TRIGGERS:
            raise ValueError(f"unknown trigger {trigger!r} (expected one of {TRIGGERS})")
        self.trigger = TRIGGERS.index(trigger)
        self.p_form = np.asarray(p, dtype=float)
        self.q_form = np.asarray(q, dtype=float)
        nf = len(self.p_form)
        order = np.lexsort((np.arange(nf), self.p_form))
        rank = np.empty(nf)
        rank[order] = np.arange(1, nf + 1)
        self.p_convoy = rank * convoy_spacing
        self.clear = np.asarray(footprint, dtype=float) + margin
        self.index = ObstacleIndex(centres, radii)
        self.ramp = float(ramp_distance)
        self.lookahead = float(lookahead)
        self.hold = float(hold_distance)
        self.enabled = bool(enabled and nf > 0)
        self.reach = np.maximum(self.p_form, self.p_convoy)
        # A slot lies |q| from the leader: none can be blocked while the leader
        # is farther than max(|q| + clearance) from every obstacle surface.
        self.slot_reach = float(np.max(np.abs(self.q_form) + self.clear)) if nf else 0.0
        self.last_blocked = np.full(nf, -np.inf)
        #: [λ, mode (0 formation, 1 convoy), previous s [m]] (see :func:`switch_update`).
        self.state = np.zeros(3)
        # Planned path: for every planned sample j, the next arc length
        # sigma >= plan_s[j] at which some follower's formation slot is blocked.
        self.plan_s = np.asarray(plan_s, dtype=float)
        if self.enabled and len(self.plan_s):
            normal = np.stack([np.sin(plan_heading), -np.cos(plan_heading)], axis=-1)
            slots = plan_xy[None, :, :] + self.q_form[:, None, None] * normal[None]
            hit = np.any(_blocked(slots, self.clear[:, None], self.index), axis=0)
            nxt = np.where(hit, self.plan_s, np.inf)
            self.plan_next = np.ascontiguousarray(np.minimum.accumulate(nxt[::-1])[::-1])
        else:
            self.plan_next = np.full(len(self.plan_s), np.inf)

    def check_start(self, start_xy: np.ndarray, start_phi: float) -> None:
        """Check the slots behind the start (the backward-extended path)."""
        if not self.enabled:
            return
        h = np.array([np.cos(start_phi), np.sin(start_phi)])
        n = np.array([np.sin(start_phi), -np.cos(start_phi)])
        sig = np.linspace(-float(self.reach.max()), 0.0, 41)
        pts = start_xy + sig[:, None] * h
        slots = pts[None, :, :] + self.q_form[:, None, None] * n
        hit = _blocked(slots, self.clear[:, None], self.index)
        last = np.where(hit, sig[None, :], -np.inf).max(axis=1)
        np.maximum(self.last_blocked, last, out=self.last_blocked)

    def update(self, leader_xy: np.ndarray, leader_phi: float, s: float,
               sigma_ref: float, leader_clearance: float | None = None,
               path: PathState | None = None) -> SwitchState:
        """Advance one control step.

        Parameters
        ----------
        leader_xy, leader_phi : the leader's current pose [m, rad].
        s : the leader's driven arc length [m].
        sigma_ref : the virtual leader's arc length along the planned path [m].
        leader_clearance : optional distance from the leader's centre to the
            nearest obstacle surface [m], if the caller has it: when it
            exceeds every slot's offset plus its clearance no slot can be
            blocked, and the per-slot check is skipped (same result).
        path : the realised leader path (:attr:`LeaderPath.state`), which the
            ``"paper"`` trigger needs; None: a path of the leader's pose alone.
        """
        if path is None:
            path = LeaderPath(np.array([leader_xy[0], leader_xy[1], leader_phi]),
                              capacity=2).state
        p, q = np.empty_like(self.p_form), np.empty_like(self.q_form)
        switched = _switch_update_plain(
            float(leader_xy[0]), float(leader_xy[1]), float(leader_phi), float(s),
            float(sigma_ref), -np.inf if leader_clearance is None else float(leader_clearance),
            plain(self.tables), plain(path), p, q)
        return SwitchState(p, q, self.lam, self.mode, switched)

    @property
    def tables(self) -> SwitchTables:
        """The live arrays and settings :func:`switch_update` works on."""
        return SwitchTables(self.p_form, self.q_form, self.p_convoy, self.clear, self.reach,
                            self.slot_reach, self.index.tables, self.plan_s, self.plan_next,
                            self.ramp, self.lookahead, self.hold, self.enabled, self.trigger,
                            self.last_blocked, self.state)

    @property
    def lam(self) -> float:
        """Blend λ ∈ [0, 1], 0 = formation, 1 = convoy."""
        return float(self.state[_LAM])

    @property
    def mode(self) -> str:
        """The target shape, "formation" or "convoy"."""
        return "convoy" if self.state[_MODE] else "formation"
