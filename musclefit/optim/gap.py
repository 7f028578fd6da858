"""The least-squares equilibrium gap of a frame the muscles cannot carry.

.. math:: \\min_x \\|A x - b\\|_2 \\ \\text{s.t.}\\ lb \\le x \\le ub,\\ G x \\le h,\\
          \\|(C_j x)_{1:}\\| \\le (C_j x)_0

The residual ``A x* - b`` at the optimum is unique (the objective is strictly convex in
it); ``x*`` is not, in general (18 equations, about a hundred forces). The front door uses
the gap to confirm a backend's infeasibility claim and to name the equations left
unbalanced; an infeasible frame of a motion pays it once.

How it is found (:class:`GapSolver`), cheapest first, each answer certified before it is
taken:

1. **Bounded-variable least squares** (:func:`bvls`, Stark and Parker's active-set method)
   over the bounds alone, started from the bound pattern of the previous frame's gap
   (consecutive infeasible frames are close: most need one small least-squares solve).
   Its least squares are numpy's (``lstsq``): LAPACK's ``dgelsy`` through scipy is 1.5x
   faster a call, but importing ``scipy.linalg`` costs 0.2-0.4 s of a process's run.
2. If its point is outside the GH cone (or breaks ``G x <= h``), the point is **moved
   within the optimal face** of the bounds-only problem, along the null space of the
   columns that may move, into the cone's inscribed polygon (:func:`into_face`: one small
   strictly convex QP in DAQP). The residual does not change.
3. The answer is taken only if :func:`certify` proves it: feasible for the exact problem
   (bounds, ``G``, the exact cones, to :data:`FEAS_TOL`) and stationary for the
   bounds-only relaxation (no gradient component ``A_i^T r`` points the way ``x_i`` can
   move, to the cosine :data:`COS_TOL`). A point feasible for the exact problem and
   optimal for a relaxation of it is optimal for the exact problem.
4. Otherwise (the cone is active at the optimum, or the active set did not settle) the
   SOCP itself, in Clarabel (:func:`gap_clarabel`); without Clarabel, the bounds-only
   answer, which then says so in its method.

Measured on ABD01 with seed 001's parameters and ``--passive`` (585 infeasible frames,
``benchmarks/bench_gap.py``, each way over all the frames in turn, in one process): steps
1-3 answered every frame, 584 by the least squares alone and 1 after the move into the cone
(152 before a frame after a move started from the moved point's bound pattern); 0.25 ms a
frame (median; mean 0.38 ms) against 2.97 ms (mean 2.98 ms) for Clarabel's SOCP. Its
residual norm was at or below Clarabel's on every frame (by up to 1.2e-7 relative: the
interior point stops short), its components within 6e-5 of the largest residual, the
equation of the largest residual the same on all 585.
"""
from __future__ import annotations

import math

import numpy as np

#: Certified stationary when no variable's gradient points the way it can move by more
#: than this cosine with the residual: ``w_i <= COS_TOL ||A_i|| ||r||`` (``w_i``: the part
#: of ``g_i = A_i^T r`` of the wrong sign for a variable at a bound, all of it for one
#: between its bounds). With ``reach_i`` the room of ``x_i``, the gap is then within
#: ``sum_i COS_TOL ||A_i|| reach_i`` of the optimum (first order).
COS_TOL = 1e-8
#: Primal tolerance of the certificate (relative, bounds, ``G`` rows and cones).
FEAS_TOL = 1e-9
#: BVLS frees a variable only when its cosine exceeds this (stricter than the certificate,
#: so that what it returns passes it).
_FREE_TOL = 1e-9
#: The residual norm in the cosines is taken at least this fraction of ``1 + max |b|``: a
#: gradient of a residual at the rounding level of the loads is rounding (measured on the
#: shoulder: cosines of 1e-11..2e-11 at gaps of 0.01 N, loads of 1e3 N).
_RN_FLOOR = 1e-6

_AT_LOWER, _FREE, _AT_UPPER = -1, 0, 1
#: Residuals within this fraction of the largest are ties, listed in equation order: a
#: moment left unbalanced at a joint is the same on both bones (to 1e-13 relative), and
#: rounding must not decide which is named first.
TIE_RTOL = 1e-9


def by_size(g) -> np.ndarray:
    """Indices of ``g`` by decreasing ``|g|``; ties (within :data:`TIE_RTOL` of the largest
    ``|g|`` of the first of them) in index order."""
    ag = np.abs(np.asarray(g, dtype=float))
    order = np.argsort(-ag, kind="stable")
    vals = ag[order].tolist()
    idx = order.tolist()
    tol = TIE_RTOL * (vals[0] if vals else 0.0)
    out, i = [], 0
    while i < len(idx):
        j = i + 1
        while j < len(idx) and vals[i] - vals[j] <= tol:
            j += 1
        out.extend(sorted(idx[i:j]))
        i = j
    return np.array(out, dtype=np.intp)


def _cosines(scale, r, g, atl, atu, fixed):
    """Per variable: the wrong-signed part of its gradient over ``||A_i|| ||r||``
    (``scale``: ``(||A_i||, floor of ||r||)`` from :func:`_scale`)."""
    colnorm, floor = scale
    rn = max(math.sqrt(float(r @ r)), floor)
    w = np.where(fixed | (atl & atu), 0.0, np.where(atl, np.maximum(-g, 0.0),
                                                     np.where(atu, np.maximum(g, 0.0), np.abs(g))))
    return w / (colnorm * rn)


def _at_bounds(x, lb, ub):
    """Which variables sit at their lower and their upper bound (to :data:`FEAS_TOL`)."""
    sx = 1.0 + np.abs(x)
    return (x - lb) <= FEAS_TOL * sx, (ub - x) <= FEAS_TOL * sx


def _scale(A, b):
    colnorm = np.sqrt((A * A).sum(axis=0))
    return np.maximum(colnorm, 1e-300), _RN_FLOOR * (1.0 + float(np.abs(b).max(initial=0.0)))


def _free_lstsq(A, b, x, on):
    """The free variables ``F`` and their least squares with the others at their values."""
    F = np.flatnonzero(on == _FREE)
    return F, np.linalg.lstsq(A[:, F], b - A @ np.where(on != _FREE, x, 0.0), rcond=None)[0]


def bvls(A, b, lb, ub, start=None, max_iter=None):
    """``min ||A x - b||`` over ``lb <= x <= ub`` by Stark and Parker's BVLS.

    ``start``: a bound pattern (int8, -1 at lower, 0 free, +1 at upper), e.g. the last
    frame's; without one, the unconstrained least squares clipped to the bounds. Bounds
    with ``lb == ub`` stay fixed. Returns ``(x, r, pattern, solves, converged)``.
    """
    m, n = A.shape
    fixed = lb == ub
    on = np.zeros(n, np.int8) if start is None or start.shape != (n,) else start.astype(np.int8, copy=True)
    on[(on == _AT_LOWER) & ~np.isfinite(lb)] = _FREE
    on[(on == _AT_UPPER) & ~np.isfinite(ub)] = _FREE
    on[fixed] = _AT_LOWER
    x = np.where(on == _AT_LOWER, lb, np.where(on == _AT_UPPER, ub, 0.0))
    solves = 0
    # start: the least squares on the free variables; those out of bounds go to them
    while (on == _FREE).any():
        F, z = _free_lstsq(A, b, x, on)
        solves += 1
        lo_v, hi_v = z < lb[F], z > ub[F]
        ok = ~(lo_v | hi_v)
        x[F[ok]] = z[ok]
        if ok.all():
            break
        x[F[lo_v]] = lb[F[lo_v]]
        on[F[lo_v]] = _AT_LOWER
        x[F[hi_v]] = ub[F[hi_v]]
        on[F[hi_v]] = _AT_UPPER
    sc = _scale(A, b)
    max_iter = 3 * n if max_iter is None else max_iter
    for _ in range(max_iter):
        r = A @ x - b
        g = A.T @ r
        atl, atu = on == _AT_LOWER, on == _AT_UPPER
        # a variable at a bound whose gradient points inwards is freed (the free ones are
        # stationary: they come from the least squares)
        s = _cosines(sc, r, g, atl, atu, fixed | (on == _FREE))
        j = int(np.argmax(s))
        if s[j] <= _FREE_TOL:
            return x, r, on, solves, True
        on[j] = _FREE
        while True:                      # Stark-Parker loop B: keep the free set feasible
            F, z = _free_lstsq(A, b, x, on)
            xF = x[F]
            solves += 1
            lbF, ubF = lb[F], ub[F]
            lv = np.flatnonzero(z < lbF)
            uv = np.flatnonzero(z > ubF)
            if not (lv.size or uv.size):
                x[F] = z
                break
            v = np.concatenate([lv, uv])
            # z[v] is past a bound that xF[v] is within: the step z - xF is nonzero there
            alpha = np.concatenate([lbF[lv] - xF[lv], ubF[uv] - xF[uv]]) / (z[v] - xF[v])
            i = int(np.argmin(alpha))
            x[F] = xF + alpha[i] * (z - xF)
            k = F[v[i]]
            if i < lv.size:
                on[k], x[k] = _AT_LOWER, lb[k]
            else:
                on[k], x[k] = _AT_UPPER, ub[k]
    r = A @ x - b
    return x, r, on, solves, False


def certify(problem, x):
    """``A x - b`` if ``x`` is a certified optimum of the gap problem (module docstring,
    step 3), else None."""
    A, b, lb, ub = problem.A_eq, problem.b_eq, problem.lb, problem.ub
    sx = 1.0 + np.abs(x)
    if ((lb - x) > FEAS_TOL * sx).any() or ((x - ub) > FEAS_TOL * sx).any():
        return None
    for C in problem.cones:
        v = np.asarray(C) @ x
        if v[0] - math.hypot(v[1], v[2]) < -FEAS_TOL * (1.0 + float(np.abs(v).max())):
            return None
    if problem.G is not None and ((problem.G @ x - problem.h) > FEAS_TOL * (1.0 + np.abs(problem.G) @ sx)).any():
        return None
    r = A @ x - b
    g = A.T @ r
    atl, atu = _at_bounds(x, lb, ub)
    if not _cosines(_scale(A, b), r, g, atl, atu, lb == ub).max(initial=0.0) <= COS_TOL:
        return None
    return r


def into_face(problem, x, r, n_facets: int = 32):
    """Move ``x`` within the optimal face of the bounds-only problem into the cones'
    inscribed polygons and ``G x <= h``: ``x + N w`` with ``N`` the null space of the
    columns free to move (gradient zero to the certificate's tolerance), ``min ||w||``
    (DAQP). The residual is unchanged. None if there is no such point."""
    import daqp

    from musclefit.optim.backends import polygon_rows

    A, lb, ub = problem.A_eq, problem.lb, problem.ub
    g = A.T @ r
    free = np.zeros(lb.size, bool)
    F = np.flatnonzero((_cosines(_scale(A, problem.b_eq), r, g, free, free, free) <= COS_TOL) & (lb < ub))
    if F.size == 0:
        return None
    AF = A[:, F]
    _, S, Vt = np.linalg.svd(AF, full_matrices=True)
    rank = int((S > 1e-12 * max(float(S.max(initial=0.0)), 1e-300)).sum())
    N = Vt[rank:].T
    d = N.shape[1]
    if d == 0:
        return None
    G, h = polygon_rows(problem, n_facets)   # G x <= h and the cones' inscribed polygons
    M = np.vstack([N, G[:, F] @ N])
    bu = np.concatenate([ub[F] - x[F], h - G @ x])
    bl = np.concatenate([lb[F] - x[F], np.full(G.shape[0], -np.inf)])
    w, _, flag, _ = daqp.solve(np.eye(d), np.zeros(d), M, bu, bl, np.zeros(bu.size, dtype=np.int32))
    if flag != 1:
        return None
    x2 = x.copy()
    x2[F] += N @ np.asarray(w, dtype=float)
    return x2


def gap_clarabel(p):
    """``min t s.t. ||A x - b|| <= t``, bounds, ``G x <= h``, cones, straight in Clarabel.

    Conic form ``A_c z + s = b_c``, ``s`` in the cones, ``z = [x, t]``: zero cone for
    fixed variables, nonnegative cone for the other finite bounds and for ``G``, one SOC
    of size m + 1 for the gap and one SOC(3) per cone. ``A_c`` is filled as one dense
    array and converted once (through cvxpy this took ~11 ms per frame on the shoulder;
    stacking scipy.sparse blocks, 9 ms; this way about 3 ms, most of it Clarabel's own).
    Returns ``(gap vector, x, method)``, or None if Clarabel does not solve it.
    """
    import clarabel
    import scipy.sparse as sp
    n, m = p.n, p.m
    fixed = p.lb == p.ub
    ilb = np.flatnonzero(np.isfinite(p.lb) & ~fixed)
    iub = np.flatnonzero(np.isfinite(p.ub) & ~fixed)
    ifx = np.flatnonzero(fixed)
    nG = 0 if p.G is None else p.G.shape[0]
    nrow = ifx.size + ilb.size + iub.size + nG + m + 1 + 3 * len(p.cones)
    Ac = np.zeros((nrow, n + 1))
    bc = np.zeros(nrow)
    cones = []
    r = 0
    if ifx.size:                                  # x_i = lb_i
        Ac[r + np.arange(ifx.size), ifx] = 1.0
        bc[r:r + ifx.size] = p.lb[ifx]
        r += ifx.size
        cones.append(clarabel.ZeroConeT(ifx.size))
    if ilb.size:                                  # x - lb >= 0
        Ac[r + np.arange(ilb.size), ilb] = -1.0
        bc[r:r + ilb.size] = -p.lb[ilb]
        r += ilb.size
    if iub.size:                                  # ub - x >= 0
        Ac[r + np.arange(iub.size), iub] = 1.0
        bc[r:r + iub.size] = p.ub[iub]
        r += iub.size
    if nG:                                        # h - G x >= 0
        Ac[r:r + nG, :n] = p.G
        bc[r:r + nG] = p.h
        r += nG
    if ilb.size + iub.size + nG:
        cones.append(clarabel.NonnegativeConeT(ilb.size + iub.size + nG))
    Ac[r, n] = -1.0                               # (t, A x - b) in SOC(m + 1)
    Ac[r + 1:r + 1 + m, :n] = -p.A_eq
    bc[r + 1:r + 1 + m] = -p.b_eq
    r += m + 1
    cones.append(clarabel.SecondOrderConeT(m + 1))
    for C in p.cones:                             # C x in SOC(3)
        Ac[r:r + 3, :n] = -C
        r += 3
        cones.append(clarabel.SecondOrderConeT(3))
    q = np.zeros(n + 1)
    q[n] = 1.0
    st = clarabel.DefaultSettings()
    st.verbose = False
    solver = clarabel.DefaultSolver(sp.csc_matrix((n + 1, n + 1)), q, sp.csc_matrix(Ac), bc, cones, st)
    sol = solver.solve()
    if sol.status != clarabel.SolverStatus.Solved:
        return None
    x = np.asarray(sol.x)[:n]
    return p.A_eq @ x - p.b_eq, x, "clarabel SOCP over bounds, G, cones"


#: ``method`` of each way :class:`GapSolver` answers.
BY_BVLS = "bounded least squares (BVLS), certified for bounds, G and cones"
BY_FACE = "bounded least squares (BVLS) moved within its optimal face into the cones, certified"
BY_BOUNDS_ONLY = "bounded least squares (BVLS) over bounds only (cones and G not met; Clarabel missing)"


class GapSolver:
    """The gap of one problem structure, frame after frame (see the module docstring).

    Keeps the bound pattern of its last answer to start the next (the residual is unique,
    so the start changes only how fast, and which of several optimal points ``x`` is
    returned). ``counts``: how many frames each method answered.
    """

    def __init__(self, n_facets: int = 32):
        self.n_facets = n_facets
        self.start = None
        self.counts = {BY_BVLS: 0, BY_FACE: 0, "clarabel": 0, BY_BOUNDS_ONLY: 0}

    def __call__(self, problem, clarabel_ok: bool = True):
        """``(gap_vector, x, method)`` of ``problem``."""
        A, b, lb, ub = problem.A_eq, problem.b_eq, problem.lb, problem.ub
        x, r_ls, on, _, converged = bvls(A, b, lb, ub, self.start)
        self.start = on if converged else None
        r = certify(problem, x)
        if r is not None:
            self.counts[BY_BVLS] += 1
            return r, x, BY_BVLS
        if converged and (problem.cones or problem.G is not None):
            x2 = into_face(problem, x, r_ls, self.n_facets)
            r = certify(problem, x2) if x2 is not None else None
            if r is not None:
                self.counts[BY_FACE] += 1
                # the next frame starts from the moved point's bound pattern: on the shoulder
                # its least squares then mostly lands in the cone (ABD01: 1 move, not 152)
                atl, atu = _at_bounds(x2, lb, ub)
                self.start = np.where(atl, _AT_LOWER, np.where(atu, _AT_UPPER, _FREE)).astype(np.int8)
                return r, x2, BY_FACE
        if clarabel_ok:
            out = gap_clarabel(problem)
            if out is not None:
                self.counts["clarabel"] += 1
                return out
        if not converged:
            from scipy.optimize import lsq_linear

            fx = lb == ub
            x = np.where(fx, lb, 0.0)
            if (~fx).any():
                x[~fx] = lsq_linear(A[:, ~fx], b - A[:, fx] @ lb[fx], bounds=(lb[~fx], ub[~fx]), method="bvls").x
        self.counts[BY_BOUNDS_ONLY] += 1
        return A @ x - b, x, BY_BOUNDS_ONLY
