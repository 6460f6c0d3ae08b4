"""Formation switching: formation → convoy → formation (paper §5).

The paper's rule: "formation has to switch to convoy when any of the virtual
robots collide with obstacle". The virtual robot of follower i is its
formation slot (p_i, q_i) of eq. (2); it *collides* when its footprint comes
within ``margin`` of an obstacle.

**Choices** (documented in docs/paper-choices.md):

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

import numpy as np

from formation_mj.geometry import ObstacleIndex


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


class FormationSwitch:
    """Formation/convoy switching for the followers.

    Parameters
    ----------
    p, q : (nf,) formation shape [m].
    footprint : (nf,) followers' footprint radii [m].
    centres, radii : obstacles [m].
    convoy_spacing, ramp_distance, margin, lookahead, hold_distance : see
        :class:`formation_mj.params.SwitchingConfig` [m].
    plan_s, plan_xy, plan_heading : the planned leader path sampled in arc
        length (k,), (k, 2), (k,) [m, m, rad].
    enabled : if False the formation is kept whatever happens.
    """

    def __init__(self, p: np.ndarray, q: np.ndarray, footprint: np.ndarray,
                 centres: np.ndarray, radii: np.ndarray, convoy_spacing: float,
                 ramp_distance: float, margin: float, lookahead: float,
                 hold_distance: float, plan_s: np.ndarray, plan_xy: np.ndarray,
                 plan_heading: np.ndarray, enabled: bool = True) -> None:
        self.p_form = np.asarray(p, dtype=float)
        self.q_form = np.asarray(q, dtype=float)
        nf = len(self.p_form)
        order = np.lexsort((np.arange(nf), self.p_form))
        rank = np.empty(nf)
        rank[order] = np.arange(1, nf + 1)
        self.p_convoy = rank * convoy_spacing
        self._clear = np.asarray(footprint, dtype=float) + margin
        self._index = ObstacleIndex(centres, radii)
        self._ramp = ramp_distance
        self._lookahead = lookahead
        self._hold = hold_distance
        self._enabled = enabled and nf > 0
        self._reach = np.maximum(self.p_form, self.p_convoy)
        # A slot lies |q| from the leader: none can be blocked while the leader
        # is farther than max(|q| + clearance) from every obstacle surface.
        self._slot_reach = float(np.max(np.abs(self.q_form) + self._clear)) if nf else 0.0
        self._last_blocked = np.full(nf, -np.inf)
        self.lam = 0.0
        self.mode = "formation"
        self._s_prev = 0.0
        # Planned path: for every planned sample j, the next arc length
        # sigma >= plan_s[j] at which some follower's formation slot is blocked.
        self._plan_s = np.asarray(plan_s, dtype=float)
        if self._enabled and len(self._plan_s):
            normal = np.stack([np.sin(plan_heading), -np.cos(plan_heading)], axis=-1)
            slots = plan_xy[None, :, :] + self.q_form[:, None, None] * normal[None]
            hit = np.any(_blocked(slots, self._clear[:, None], self._index), axis=0)
            nxt = np.where(hit, self._plan_s, np.inf)
            self._plan_next = np.minimum.accumulate(nxt[::-1])[::-1]
        else:
            self._plan_next = np.full(len(self._plan_s), np.inf)

    def check_start(self, start_xy: np.ndarray, start_phi: float) -> None:
        """Check the slots behind the start (the backward-extended path)."""
        if not self._enabled:
            return
        h = np.array([np.cos(start_phi), np.sin(start_phi)])
        n = np.array([np.sin(start_phi), -np.cos(start_phi)])
        sig = np.linspace(-float(self._reach.max()), 0.0, 41)
        pts = start_xy + sig[:, None] * h
        slots = pts[None, :, :] + self.q_form[:, None, None] * n
        hit = _blocked(slots, self._clear[:, None], self._index)
        last = np.where(hit, sig[None, :], -np.inf).max(axis=1)
        self._last_blocked = np.maximum(self._last_blocked, last)

    def update(self, leader_xy: np.ndarray, leader_phi: float, s: float,
               sigma_ref: float, leader_clearance: float | None = None) -> SwitchState:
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
        """
        switched = False
        if self._enabled:
            if leader_clearance is None or leader_clearance <= self._slot_reach:
                n = np.array([np.sin(leader_phi), -np.cos(leader_phi)])
                slots = leader_xy + self.q_form[:, None] * n
                hit = _blocked(slots, self._clear, self._index)
                self._last_blocked = np.where(hit, s, self._last_blocked)
            j = int(np.searchsorted(self._plan_s, sigma_ref, side="left"))
            j = min(j, len(self._plan_s) - 1)
            ahead = len(self._plan_s) > 0 and self._plan_next[j] <= sigma_ref + self._lookahead
            behind = bool(np.any(self._last_blocked >= s - self.p_form))
            if self.mode == "formation" and (ahead or behind):
                self.mode, switched = "convoy", True
            elif self.mode == "convoy" and not ahead and bool(
                    np.all(self._last_blocked < s - self._reach - self._hold)):
                self.mode, switched = "formation", True
            step = max(s - self._s_prev, 0.0) / self._ramp
            target = 1.0 if self.mode == "convoy" else 0.0
            self.lam = min(self.lam + step, target) if target > self.lam else max(
                self.lam - step, target)
        self._s_prev = s
        lam = self.lam
        p = (1.0 - lam) * self.p_form + lam * self.p_convoy
        q = (1.0 - lam) * self.q_form
        return SwitchState(p, q, lam, self.mode, switched)
