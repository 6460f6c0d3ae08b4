"""Quadratic programs for the safety filter: an exact dense solver in numba, and wrappers.

:func:`gi_solve` is the Goldfarb–Idnani dual active-set method (Goldfarb and
Idnani, "A numerically stable dual method for solving strictly convex
quadratic programs", Math. Programming 27, 1983) for

    min ½ xᵀ diag(H) x + gᵀx   subject to  A x >= b,

exact up to rounding, started from the unconstrained minimiser (so a QP
whose few active rows are near the nominal command takes a few
iterations). ``_Proxsuite``, ``_Osqp`` and ``_Clarabel`` wrap the external
solvers for the same problem with a penalised slack per row (the large
problems :func:`gi_solve` is not meant for); each imports its library only
when built (:func:`make_solver`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

#: "Infinity" for the one-sided rows of the external solvers.
_BIG = 1e20

@njit(cache=True, inline="always")
def _dot(a, b, n):
    s = 0.0
    for j in range(n):
        s += a[j] * b[j]
    return s


@njit(cache=True)
def _spd_solve(S, rhs, q):
    """Solve S y = rhs for a small symmetric positive definite S (Cholesky, no BLAS)."""
    L = np.zeros((q, q))
    for j in range(q):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        d = np.sqrt(max(d, 1e-300))
        L[j, j] = d
        for i in range(j + 1, q):
            v = S[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
    y = np.empty(q)
    for i in range(q):
        v = rhs[i]
        for k in range(i):
            v -= L[i, k] * y[k]
        y[i] = v / L[i, i]
    for i in range(q - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, q):
            v -= L[k, i] * y[k]
        y[i] = v / L[i, i]
    return y


@njit(cache=True)
def gi_solve(Hd, g, A, b, max_iter, x, mult):
    """min ½ xᵀ diag(Hd) x + gᵀx  s.t.  A x ≥ b: the dual active-set method.

    Goldfarb & Idnani, Math. Programming 27 (1983): start at the unconstrained
    minimiser, add the most violated constraint, take the primal-dual step,
    drop constraints whose multiplier would turn negative; finite and exact
    for a strictly convex QP. The projections are recomputed from the active
    normals at each step (a q×q solve), which is cheap at the sizes it is
    used for. Writes x (n,) and mult (mc,) (0 for inactive constraints).
    Returns (status, iterations): 0 solved, 1 infeasible, 2 iteration limit.
    """
    n = Hd.size
    mc = A.shape[0]
    hinv = 1.0 / Hd
    for j in range(n):
        x[j] = -g[j] * hinv[j]
    act = np.empty(n, np.int64)
    u = np.zeros(n + 1)
    q = 0
    it = 0
    isact = np.zeros(mc, np.bool_)
    norms = np.empty(mc)
    for k in range(mc):
        norms[k] = max(np.sqrt(_dot(A[k], A[k], n)), 1e-300)
    z = np.empty(n)
    r = np.empty(n)
    while True:
        p = -1
        worst = 0.0
        for k in range(mc):
            if isact[k]:
                continue
            s = (_dot(A[k], x, n) - b[k]) / norms[k]
            if s < worst - 1e-12 * (1.0 + abs(b[k]) / norms[k]):
                worst = s
                p = k
        if p < 0:
            mult[:] = 0.0
            for j in range(q):
                mult[act[j]] = u[j]
            return 0, it
        up = 0.0  # multiplier of p
        while True:
            it += 1
            if it > max_iter:
                mult[:] = 0.0
                for j in range(q):
                    mult[act[j]] = u[j]
                return 2, it
            ap = A[p]
            if q > 0:
                M = np.empty((q, n))
                for j in range(q):
                    M[j] = A[act[j]] * hinv
                S = np.empty((q, q))
                for j in range(q):
                    for c2 in range(q):
                        S[j, c2] = _dot(M[j], A[act[c2]], n)
                rhs_ = np.empty(q)
                for j in range(q):
                    rhs_[j] = _dot(M[j], ap, n)
                rr = _spd_solve(S, rhs_, q)
                for j in range(q):
                    r[j] = rr[j]
                for j in range(n):
                    z[j] = ap[j] * hinv[j]
                for c2 in range(q):
                    for j in range(n):
                        z[j] -= M[c2, j] * rr[c2]
            else:
                for j in range(n):
                    z[j] = ap[j] * hinv[j]
            t1 = np.inf
            kd = -1
            for j in range(q):
                if r[j] > 1e-14 and u[j] / r[j] < t1:
                    t1 = u[j] / r[j]
                    kd = j
            zn = _dot(z, ap, n)
            t2 = np.inf
            if zn > 1e-14 * norms[p] * norms[p] * hinv.max():
                t2 = -(_dot(ap, x, n) - b[p]) / zn
            t = min(t1, t2)
            if t == np.inf:
                mult[:] = 0.0
                return 1, it
            if t2 < np.inf:
                for j in range(n):
                    x[j] += t * z[j]
            for j in range(q):
                u[j] -= t * r[j]
            up += t
            if t2 <= t1:  # full step: p joins the active set
                act[q] = p
                u[q] = up
                isact[p] = True
                q += 1
                break
            # partial step: drop kd
            isact[act[kd]] = False
            for j in range(kd, q - 1):
                act[j] = act[j + 1]
                u[j] = u[j + 1]
            q -= 1


class _Proxsuite:
    def __init__(self, eps: float, dense: bool = True) -> None:
        import proxsuite

        self._px = proxsuite.proxqp
        self._dense = dense
        self._eps = eps

    def solve(self, w, rho1, rho2, unom, G, b, lo, hi, x0):
        nv, mq = unom.size, b.size
        nz = nv + mq
        Hd = np.concatenate([w, np.full(mq, rho2)])
        g = np.concatenate([-w * unom, np.full(mq, rho1)])
        lb = np.concatenate([lo, np.zeros(mq)])
        ub = np.concatenate([hi, np.full(mq, _BIG)])
        x_init = np.concatenate([x0, np.maximum(0.0, b - G @ x0)])
        big = np.full(mq, _BIG)
        if self._dense:
            C = np.zeros((mq, nz))
            C[:, :nv] = G.toarray()
            C[np.arange(mq), nv + np.arange(mq)] = 1.0
            res = self._px.dense.solve(
                np.diag(Hd), g, None, None, C, b, big, lb, ub, x=x_init,
                eps_abs=self._eps, eps_rel=0.0, verbose=False,
                initial_guess=self._px.InitialGuess.WARM_START)
        else:
            C = sp.hstack([G, sp.identity(mq, format="csc")], format="csc")
            A = sp.vstack([C, sp.identity(nz, format="csc")], format="csc")
            res = self._px.sparse.solve(
                sp.diags(Hd, format="csc"), g, None, None, A,
                np.concatenate([b, lb]), np.concatenate([big, ub]), x=x_init,
                eps_abs=self._eps, eps_rel=0.0, verbose=False,
                initial_guess=self._px.InitialGuess.WARM_START)
        return res.x[:nv], str(res.info.status).rsplit(".", 1)[-1], int(res.info.iter)


class _Osqp:
    def __init__(self, eps: float) -> None:
        import osqp

        self._osqp = osqp
        self._eps = 0.1 * eps  # ADMM: polishing rarely succeeds with the linear slack cost

    def solve(self, w, rho1, rho2, unom, G, b, lo, hi, x0):
        nv, mq = unom.size, b.size
        nz = nv + mq
        P = sp.diags(np.concatenate([w, np.full(mq, rho2)]), format="csc")
        q = np.concatenate([-w * unom, np.full(mq, rho1)])
        A = sp.vstack([sp.hstack([G, sp.identity(mq)]), sp.identity(nz)], format="csc")
        lower = np.concatenate([b, lo, np.zeros(mq)])
        upper = np.concatenate([np.full(mq, np.inf), hi, np.full(mq, np.inf)])
        prob = self._osqp.OSQP()
        prob.setup(P, q, A, lower, upper, verbose=False, eps_abs=self._eps, eps_rel=self._eps,
                   polishing=True, warm_starting=True, max_iter=20000)
        prob.warm_start(x=np.concatenate([x0, np.maximum(0.0, b - G @ x0)]),
                        y=np.zeros(mq + nz))
        res = prob.solve(raise_error=False)
        return res.x[:nv], str(res.info.status), int(res.info.iter)


class _Clarabel:
    def __init__(self, eps: float) -> None:
        import clarabel

        self._cl = clarabel
        self._settings = clarabel.DefaultSettings()
        self._settings.verbose = False
        self._settings.tol_gap_abs = self._settings.tol_gap_rel = max(eps, 1e-10)
        self._settings.tol_feas = max(eps, 1e-10)

    def solve(self, w, rho1, rho2, unom, G, b, lo, hi, x0):
        nv, mq = unom.size, b.size
        P = sp.diags(np.concatenate([w, np.full(mq, rho2)]), format="csc")
        q = np.concatenate([-w * unom, np.full(mq, rho1)])
        eye = sp.identity(nv + mq)
        A = sp.vstack([sp.hstack([-G, -sp.identity(mq)]),
                       sp.hstack([sp.identity(nv), sp.csc_matrix((nv, mq))]), -eye],
                      format="csc")
        rhs = np.concatenate([-b, hi, -lo, np.zeros(mq)])
        sol = self._cl.DefaultSolver(P, q, A, rhs,
                                     [self._cl.NonnegativeConeT(mq + 2 * nv + mq)],
                                     self._settings)
        res = sol.solve()
        return np.asarray(res.x)[:nv], str(res.status), int(res.iterations)


def make_solver(name: str, eps: float):
    if name == "proxsuite":
        return _Proxsuite(eps, dense=True)
    if name == "proxsuite-sparse":
        return _Proxsuite(eps, dense=False)
    if name == "osqp":
        return _Osqp(eps)
    return _Clarabel(eps)


# -- the filter ------------------------------------------------------------------------------
