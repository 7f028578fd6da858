"""Backend ``daqp``: the fast direct path. DAQP (dual active set) on the reduced problem.

Reduction (chosen over regularisation because it is exact and leaves a strictly convex
QP): the reaction variables ``r`` (every variable not in the criterion: joint reaction
components, contact forces, ligament tension) appear only in the equilibrium, their
bounds, ``G`` and the cones. Split ``y = [y_O, r]`` (``y_O``: muscles and reserves),
``A = [A_O, A_E]`` and factor ``A_E = Q R`` (complete QR; ``A_E`` must have full column
rank, i.e. the reactions are determined by the loads). Then

.. math::
    r = r_0 - K y_O,\\quad r_0 = R_1^{-1} Q_1^T b,\\quad K = R_1^{-1} Q_1^T A_O,
    \\qquad Q_2^T A_O\\, y_O = Q_2^T b,

and the reaction bounds / ``G`` rows / polygon rows become general rows in ``y_O``.
The criterion is ``sum (c_i y_i - d_i)^2 (+ q ||z||^2)``, i.e. a diagonal Hessian
``H = 2 diag(c^2)`` that is positive definite whenever every weight is > 0 (DAQP's
automatic proximal regularisation covers zero weights). The full ``y`` is rebuilt from
``r = r_0 - K y_O``; the front door checks the residuals on the full problem.

Cones become inscribed polygons (option ``n_facets``, default 32). ``minmax``: stage 1
is an LP in ``[y_O, t]`` solved by HiGHS; stage 2 is the QP with the extra simple bounds
``y_i <= (f_i + t_b) / e_i``. Warm start: the previous frame's active set (DAQP
``sense`` flags) from ``warm.extras["daqp_sense"]``, and for minmax the previous simplex
basis from ``warm.extras["highs_basis"]``.

Chosen by measurement (``python -m musclefit.optim._measure``; 110 variables, 18
equations, 98 muscles, 32-facet GH polygon, 2 shared cores, medians over 200 drifting
frames): bare ``daqp.Model`` update + solve 0.094 ms cold (40 iterations) and 0.035 ms
warm (1 iteration); this backend including the reduction 0.20 / 0.14 ms; the whole
``Solver.solve(check=False)`` 0.27 / 0.21 ms. OSQP used directly (``osqp_direct``,
eps 1e-9 + polish) on the same frames: 18 / 14 ms (1600 / 1175 ADMM iterations).
minmax: HiGHS LP (cold ~170 simplex iterations, 3.4 ms; warm basis 0-5 iterations,
1.3 ms) then DAQP.

The cubed criterion (``power`` 3, the ``SOCP/power-cone`` kind) is solved by SQP on the
same reduced problem (:func:`cubic_sqp`): Newton models of the separable cube, each a QP
with DAQP's fixed Hessian ``2 I`` after a rescaling of the variables, the first taken at
the previous frame's activations, an exact line search on the cube. Measured on ABD01's
1,091 frames (batched): 1-7 SQP steps a frame (median 4 DAQP iterations in all), 0.5 ms a
frame with the set-up, against Clarabel's 17 ms; its optimum is lower than Clarabel's on
every frame compared (Clarabel's interior point stops 1e-8..3e-6 short on this flat
objective, and ends some frames "optimal_inaccurate").

Batched (:func:`solve_many`, reached through :func:`musclefit.optim.solve_many`): for every
kind the reduction of a chunk of frames is done in stacked numpy operations, block by
block (:data:`BLOCK` frames), and the frame loop only updates and solves one
``daqp.Model`` (for the cubed criterion: the SQP's steps; for min-max: first its LP stage
on one warm-started HiGHS, :class:`MinmaxLP`). Measured on ABD01's 1,091 frames, min-max:
1.3 ms a frame batched against 1.8 ms per frame, the same t* to 1e-13 and forces to 1e-6 N;
the LP is most of it.
"""
from __future__ import annotations

import math
import os
import sys
import time

import daqp
import numpy as np

from musclefit.optim.backends import RawBatch, RawResult, polygon_rows
from musclefit.optim.criteria import CONE, LP_QP, MINMAX_ABS_SLACK, MINMAX_REL_SLACK, QP

#: DAQP exitflag -> musclefit status.
STATUS = {1: "optimal", 2: "failed",  # 2: optimal only after softening constraints
          -1: "infeasible", -2: "failed", -3: "failed", -4: "failed", -5: "failed",
          -6: "failed"}

#: HiGHS model status (name) -> musclefit status, for the LP stage of minmax. Every
#: other status (time/iteration limits, unbounded, unknown, ...) is a failure.
HIGHS_STATUS = {"kOptimal": "optimal", "kInfeasible": "infeasible",
                **{k: "failed" for k in (
                    "kNotset", "kLoadError", "kModelError", "kPresolveError", "kSolveError",
                    "kPostsolveError", "kModelEmpty", "kUnboundedOrInfeasible", "kUnbounded",
                    "kObjectiveBound", "kObjectiveTarget", "kTimeLimit", "kIterationLimit",
                    "kUnknown", "kSolutionLimit", "kInterrupt", "kMemoryLimit",
                    "kHighsInterrupt")}}

_ACTIVE, _LOWER, _EQ = 1, 2, 5   # DAQP sense bits
_B_LOWER, _B_BASIC, _B_UPPER, _B_ZERO, _B_NONBASIC = 0, 1, 2, 3, 4   # HighsBasisStatus values
#: Primal and dual feasibility tolerance (relative) of a basis re-used by :class:`MinmaxLP`;
#: HiGHS solves to 1e-10.
BASIS_TOL = 1e-9
_LP_FAILED = -100                # solve_many's flag of a min-max frame whose LP stage failed
_LAPACK = None


def _lapack():
    """LAPACK's dgeqrf, dorgqr and BLAS's dtrsm, imported at first use (scipy.linalg costs
    0.3 s of start-up, and the batched path does not need them).

    The upper-triangular solve is BLAS dtrsm (it reads only the upper triangle of qr), not
    LAPACK dtrtrs: OpenBLAS's own dtrtrs is multithreaded even at 12 x 12 and, on the busy
    2-core machine, took 1.3 ms per call with worker threads spinning (measured by their CPU
    ticks), turning a 0.2 ms frame into 6-16 ms."""
    global _LAPACK
    if _LAPACK is None:
        from scipy.linalg import blas, lapack

        _LAPACK = (lapack.dgeqrf, lapack.dorgqr, blas.dtrsm)
    return _LAPACK
# DAQP defaults except iter_limit (a frame never needs more than a few hundred changes).
DEFAULTS = dict(primal_tol=1e-9, iter_limit=2000)
#: Frames set up together by :func:`solve_many` (its arrays stay in cache; measured).
BLOCK = 128
#: The cubed criterion's SQP: stop when the step moves no activation by more than SQP_TOL
#: (in the normalised activations, ~1); hand the frame back after SQP_MAXIT steps.
SQP_TOL = 1e-10
SQP_RTOL = 1e-15
SQP_MAXIT = 60
#: Curvature floor of the SQP model, relative to the largest activation (the cube's
#: curvature 6a vanishes at a = 0, where the QP step would be unbounded).
SQP_AMIN = 1e-4


#: A frame is proven infeasible by a Farkas multiplier when its bound (below) exceeds
#: this fraction of the bound's scale, plus the box violation DAQP's primal tolerance allows.
FARKAS_TOL = 1e-9


def farkas_bound(lam, R, rl, ru, lo, hi):
    """How far the multiplier ``lam`` proves ``rl <= R z <= ru`` unsolvable within the box
    ``lo <= z <= hi``: ``(L, scale, sum |R^T lam|)``, infeasible if ``L > 0``.

    For a feasible ``z``, ``(R^T lam)^T z = lam^T (R z) <= sum_{lam_j > 0} lam_j ru_j +
    sum_{lam_j < 0} lam_j rl_j`` (an equality row, ``rl = ru``, takes either sign), while
    the box gives ``(R^T lam)^T z >= sum_i min(c_i lo_i, c_i hi_i)``, ``c = R^T lam``.
    ``L`` is the second minus the first: if it is positive no ``z`` is feasible, whatever
    ``lam`` is. Here the rows are some of the reduced problem's (the equations the reactions
    leave to the muscles and the reaction bounds; the GH polygon is left out, a relaxation)
    and the box the muscles' bounds, so ``L > 0`` proves the frame infeasible. An infinite bound met by a coefficient of the
    wrong sign gives ``L = -inf``.
    """
    c = R.T @ lam
    with np.errstate(invalid="ignore"):
        low = np.where(c == 0.0, 0.0, np.minimum(c * lo, c * hi))
        up = np.where(lam > 0.0, lam * ru, np.where(lam < 0.0, lam * rl, 0.0))
    ac = np.abs(c)
    sc = float(ac @ np.maximum(np.abs(lo), np.abs(hi))) + float(np.abs(up).sum())
    return float(low.sum()) - float(up.sum()), sc, float(ac.sum())


def farkas_proves(lam, R, rl, ru, lo, hi, primal_tol):
    """Whether ``lam`` proves the frame infeasible (:func:`farkas_bound` positive), with a
    margin for rounding (:data:`FARKAS_TOL`) and for a box violation of ``primal_tol``, so
    that DAQP could not have called the frame feasible either."""
    L, sc, c1 = farkas_bound(lam, R, rl, ru, lo, hi)
    return math.isfinite(L) and math.isfinite(sc) and L > FARKAS_TOL * sc + primal_tol * c1


#: The weight of ``||z||^2`` beside ``||s||^2`` in :func:`farkas_multiplier`'s QP (scaled
#: variables): small enough to leave the residual as good as the least squares' (to 1e-5
#: relative on the shoulder), large enough for DAQP's factorisation.
MULTIPLIER_EPS = 1e-6


def farkas_multiplier(R, rl, ru, lo, hi):
    """A Farkas multiplier of ``rl <= R z <= ru`` within the box ``lo <= z <= hi``, or None
    if the one found does not prove them infeasible.

    The least squares ``min ||R z - w||`` over ``z`` in the box and ``w`` in ``[rl, ru]``
    has a residual ``s = R z* - w*`` whose bound (:func:`farkas_bound`) is ``||s||^2`` (its
    optimality conditions): positive exactly when the rows cannot be met. It is solved as
    the QP ``min ||s||^2 + eps ||z||^2`` s.t. ``rl <= R z - s <= ru``, box, by one cold DAQP
    solve (0.3-1 ms on the shoulder, where a bounded-variable least squares took 15-25 ms
    from a cold start), and ``s``, cleaned of the rounding that meets an infinite bound,
    is taken only if it proves the rows infeasible.
    """
    nr, k = R.shape
    n = k + nr
    H = np.diag(np.concatenate([np.full(k, MULTIPLIER_EPS), np.ones(nr)]))
    inf = np.full(nr, np.inf)
    sense = np.zeros(n + nr, dtype=np.int32)
    sense[n:][rl == ru] = _EQ
    x, _, flag, _ = daqp.solve(H, np.zeros(n), np.hstack([R, -np.eye(nr)]), np.concatenate([hi, inf, ru]),
                               np.concatenate([lo, -inf, rl]), sense)
    if flag != 1:
        return None
    r = np.asarray(x[k:], dtype=float)
    lam = np.where((r > 0.0) & ~np.isfinite(ru) | (r < 0.0) & ~np.isfinite(rl), 0.0, r)
    return lam if farkas_proves(lam, R, rl, ru, lo, hi, 0.0) else None


def _multiplier(Q2T, R, rl, ru, lo, hi):
    """:func:`farkas_multiplier` of a frame, its equations' part in the equations' space
    (``Q_2`` changes from frame to frame): ``(r, the other rows' multipliers)`` or None."""
    lam = farkas_multiplier(R, rl, ru, lo, hi)
    if lam is None:
        return None
    q = Q2T.shape[0]
    return Q2T.T @ lam[:q], lam[q:]


def _sense_of(lam, sense0):
    """DAQP sense flags of the active set ``lam`` (1 upper, 3 lower), equalities from sense0."""
    a = np.where(lam > 0.0, _ACTIVE, np.where(lam < 0.0, _ACTIVE | _LOWER, 0)).astype(np.int32)
    return a, np.maximum(a, sense0)


def cubic_sqp(update, solve, rows, bl, bu, d, sense0, sense, a0=None):
    """``min sum (z_i - d_i)^3`` over ``bl <= [z; rows z] <= bu`` (with ``z >= d`` among
    ``bl``) by sequential quadratic programming on a DAQP model whose Hessian is ``2 I``.

    The objective is convex where ``z >= d`` and separable, so each step solves its Newton
    model exactly as a QP: with ``a = z_k - d``, gradient ``g = 3 a^2`` and curvature
    ``h = 6 max(a, SQP_AMIN max a)``, the model ``g'(z - z_k) + (z - z_k)' diag(h) (z - z_k) / 2``
    in the variables ``u = sqrt(h / 2) z`` has DAQP's fixed Hessian ``2 I``: only the linear
    term, the columns of ``rows`` and the simple bounds are rescaled. The first model is
    taken at ``d + a0`` (``a0``: the previous frame's activations, in these units), or is
    ``min sum (z - d)^2`` without one; its answer is feasible, and every later iterate is a
    convex combination of feasible points, at the exact minimiser of the cubic along the
    step (the root of a quadratic). The active set warm-starts each QP from the last.

    Converged: the step is below :data:`SQP_TOL`, or its first-order gain is below
    :data:`SQP_RTOL` of the objective. Returns ``(z, flag, iterations, lam, steps)``; ``z``
    None unless DAQP's flags were 1 and it converged within :data:`SQP_MAXIT` steps (else
    ``flag`` 0).
    """
    k = d.size
    if a0 is None:
        update(f=-2.0 * d, A=rows, bupper=bu, blower=bl, sense=sense)
    else:
        h = 6.0 * np.maximum(a0, SQP_AMIN * max(float(a0.max()), 1e-12))
        s = np.sqrt(0.5 * h)
        bus, bls = bu.copy(), bl.copy()
        bus[:k] *= s
        bls[:k] *= s
        update(f=(3.0 * a0 * a0 - h * (d + a0)) / s, A=rows / s, bupper=bus, blower=bls, sense=sense)
    x, _, flag, info = solve()
    iters = int(info.get("iterations", 0))
    if flag != 1:
        return None, flag, iters, None, 0
    z = np.asarray(x, dtype=float) if a0 is None else np.asarray(x, dtype=float) / s
    z = z.copy()
    lam = info["lam"]
    bus, bls = bu.copy(), bl.copy()
    for step in range(1, SQP_MAXIT + 1):
        a = np.maximum(z - d, 0.0)
        h = 6.0 * np.maximum(a, SQP_AMIN * max(float(a.max()), 1e-12))
        s = np.sqrt(0.5 * h)
        np.multiply(bu[:k], s, out=bus[:k])
        np.multiply(bl[:k], s, out=bls[:k])
        _, sense = _sense_of(lam, sense0)
        update(f=(3.0 * a * a - h * z) / s, A=rows / s, bupper=bus, blower=bls, sense=sense)
        x, _, flag, info = solve()
        iters += int(info.get("iterations", 0))
        if flag != 1:
            return None, flag, iters, None, step
        lam = info["lam"]
        dz = np.asarray(x) / s - z
        # the cubic along the step: phi'(t) / 3 = A0 + 2 A1 t + A2 t^2 (convex: phi' rises)
        A0 = float(np.dot(a * a, dz))
        A1 = float(np.dot(a, dz * dz))
        A2 = float(np.dot(dz * dz, dz))
        # converged: the step is below SQP_TOL, or what it would gain (3 A0 to first order)
        # is below SQP_RTOL of J: the QP's answers are exact to rounding only, so near the
        # optimum their step stops being a descent direction (A0 >= 0)
        if float(np.max(np.abs(dz))) <= SQP_TOL or -3.0 * A0 <= SQP_RTOL * float(np.dot(a * a, a)):
            return z, 1, iters, lam, step
        t = 1.0
        if A0 + 2.0 * A1 + A2 > 0.0:
            den = A1 + math.sqrt(max(A1 * A1 - A0 * A2, 0.0))
            if den > 0.0:
                t = min(-A0 / den, 1.0)            # the root in (0, 1), without cancellation
        z += t * dz
    return None, 0, iters, None, SQP_MAXIT


class Reduced:
    """Per-structure index bookkeeping of the reaction elimination."""

    def __init__(self, std, n_facets):
        N = std.N
        self.O = np.concatenate([std.obj_idx, std.z_idx]).astype(np.intp)
        mask = np.ones(N, bool)
        mask[self.O] = False
        self.E = np.flatnonzero(mask)
        self.nO, self.nE = self.O.size, self.E.size
        self.k = std.obj_idx.size
        lbE, ubE = std.lb[self.E], std.ub[self.E]
        self.jr = np.flatnonzero(np.isfinite(lbE) | np.isfinite(ubE))
        self.Ejr = self.E[self.jr]
        self.n_facets = n_facets
        self.m = std.A.shape[0]
        if self.nE > self.m:
            raise ValueError(f"{self.nE} reaction variables but only {self.m} equations: the "
                             "reactions are not determined by equilibrium; use clarabel")
        self.neq = self.m - self.nE
        Gp, _ = polygon_rows(std, n_facets)
        self.npoly = 0 if Gp is None else Gp.shape[0]
        self.nrows = self.neq + self.jr.size + self.npoly
        self.lo_poly = np.full(self.npoly, -np.inf)
        self._pad = np.zeros((self.m, self.m), order="F")

    def reduce(self, std):
        """Return (rows, lo, hi, r0, K) of the reduced problem, None if rank-deficient,
        or "infeasible" if a row without variables is violated.

        ``rows y_O`` in ``[lo, hi]``: first the ``neq`` equalities, then the reaction
        bounds, then ``G`` and polygon rows.
        """
        A, b = std.A, std.b
        AO = A[:, self.O]
        nE, neq = self.nE, self.neq
        rows = np.empty((self.nrows, self.nO))
        lo = np.empty(self.nrows)
        hi = np.empty(self.nrows)
        if nE:
            # Householder QR straight from LAPACK (np.linalg.qr costs 2x in wrappers)
            _geqrf, _orgqr, _trsm = _lapack()
            qr, tau, _, info = _geqrf(A[:, self.E])
            dg = np.abs(np.diagonal(qr))
            if info != 0 or dg.min() <= 1e-10 * max(dg.max(), 1e-300):
                return None
            self._pad[:, :nE] = qr
            Q, _, info = _orgqr(self._pad, tau)
            # W = [R1^-1 Q1^T; Q2^T]: one product gives K, r0 and the reduced equalities
            W = np.empty((self.m, self.m))
            W[:nE] = _trsm(1.0, qr[:nE], Q[:, :nE].T)
            W[nE:] = Q[:, nE:].T
            WA = W @ AO
            Wb = W @ b
            K, r0 = WA[:nE], Wb[:nE]
            rows[:neq] = WA[nE:]
            lo[:neq] = hi[:neq] = Wb[nE:]
        else:
            K = np.zeros((0, self.nO))
            r0 = np.zeros(0)
            rows[:neq] = AO
            lo[:neq] = hi[:neq] = b
        j1 = neq + self.jr.size
        if self.jr.size:
            rows[neq:j1] = -K[self.jr]
            r0j = r0[self.jr]
            lo[neq:j1] = std.lb[self.Ejr] - r0j
            hi[neq:j1] = std.ub[self.Ejr] - r0j
        if self.npoly:
            Gp, hp = polygon_rows(std, self.n_facets)
            GE = Gp[:, self.E]
            rows[j1:] = Gp[:, self.O] - GE @ K
            hi[j1:] = hp - GE @ r0
            lo[j1:] = self.lo_poly
        # A row with (numerically) no coefficients is a constant: DAQP cannot act on it
        # (it reported "optimal" for 0 >= 7), so decide it here and neutralise it.
        zero = np.abs(rows).max(axis=1) <= 1e-12 * (1.0 + np.abs(rows).max())
        if zero.any():
            tol = 1e-9 * (1.0 + np.abs(b).max())
            if np.any(lo[zero] > tol) or np.any(hi[zero] < -tol):
                return "infeasible"
            lo[zero] = -np.inf
            hi[zero] = np.inf
        return rows, lo, hi, r0, K

    def full(self, std, yO, r0, K):
        y = np.empty(std.N)
        y[self.O] = yO
        if self.nE:
            y[self.E] = r0 - K @ yO
        return y



def _quiet_highs(highspy):
    """A HiGHS instance that prints nothing: its C++ constructor writes a licence banner to
    file descriptor 1 before any option can be set, so that descriptor points at
    /dev/null while it runs (Python's own sys.stdout is flushed first and untouched)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            h = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    h.setOptionValue("output_flag", False)
    return h


def highs_statuses(h, lo, hi, rlo, rhi, sol=None):
    """The column and row statuses (``HighsBasisStatus`` values, int8 arrays) of HiGHS's
    optimal basis, read from its basic variables and its solution: reading
    ``getBasis().col_status`` converts every entry to a Python enum, 3 to 6 times the cost.

    A nonbasic variable sits exactly at the bound its status names; one whose two bounds
    are equal (a fixed column, an equality row) is named here at its lower (column) or
    upper (row) bound, where HiGHS may name either: it sits at both, so what the statuses
    say about the vertex is the same. Where a nonbasic value is at neither of its finite
    bounds the statuses are read from HiGHS's basis itself. ``sol``: the caller's
    ``h.getSolution()``, if it has it."""
    _, bv = h.getBasicVariables()
    bv = np.asarray(bv)
    sol = h.getSolution() if sol is None else sol
    xv = np.asarray(sol.col_value, dtype=float)
    rv = np.asarray(sol.row_value, dtype=float)
    cs = np.where(xv == lo, _B_LOWER, np.where(xv == hi, _B_UPPER, _B_ZERO)).astype(np.int8)
    rs = np.where(rv == rhi, _B_UPPER, np.where(rv == rlo, _B_LOWER, _B_ZERO)).astype(np.int8)
    cs[bv[bv >= 0]] = _B_BASIC
    rs[-1 - bv[bv < 0]] = _B_BASIC
    if (((cs == _B_ZERO) & (np.isfinite(lo) | np.isfinite(hi))).any()
            or ((rs == _B_ZERO) & (np.isfinite(rlo) | np.isfinite(rhi))).any()):
        b = h.getBasis()
        cs = np.fromiter(map(int, b.col_status), np.int8, len(b.col_status))
        rs = np.fromiter(map(int, b.row_status), np.int8, len(b.row_status))
    return cs, rs


class MinmaxLP:
    """Stage 1 of min-max, ``min t  s.t.  e_i y_i - f_i <= t`` and the reduced rows, in one
    HiGHS instance re-used frame after frame.

    Row-wise matrix: the dense reduced rows, then one row ``e_i y_i - t`` per muscle
    (pattern fixed per size, values per frame). ``basis``: the previous frame's simplex
    basis (warm start; a cold solve takes ~170 simplex iterations, a warm one 0-5).

    Before HiGHS runs, the previous frame's optimal basis is tried on this frame
    (:meth:`_verified`): its basic solution is computed with one dense solve, and if it
    is primal and dual feasible (to :data:`BASIS_TOL`) it is this frame's optimum, the
    same vertex HiGHS's warm start would begin from and stop at (HiGHS's own set-up of
    the model, the scaling and the factorisation cost more than the LP's iterations).
    Otherwise HiGHS solves the frame from that basis as before. ``reused`` counts the
    frames answered by the verified basis.
    """

    def __init__(self):
        import highspy

        self.highs = _quiet_highs(highspy)
        # t* must be accurate to well below the stage-2 slack (1e-3 relative).
        self.highs.setOptionValue("primal_feasibility_tolerance", 1e-10)
        self.highs.setOptionValue("dual_feasibility_tolerance", 1e-10)
        # presolve off: on these small dense LPs it costs more than it saves (4.2 vs
        # 2.9 ms cold, measured) and it would discard the warm-start basis
        self.highs.setOptionValue("presolve", "off")
        # no scaling (the LP is already in the scaled variables z = c y) and devex pricing
        # (a warm start runs 0-5 iterations: steepest-edge weights cost more to set up than
        # they save): the batched ABD01 min-max, side by side, 0.75-0.77 against 0.99-1.21 ms
        # a frame with HiGHS on every frame, t* equal to 1e-13 relative on all 1,091 frames
        self.highs.setOptionValue("simplex_scale_strategy", 0)
        self.highs.setOptionValue("simplex_dual_edge_weight_strategy", 1)
        self._shape = None
        self._basis = None     # the HiGHS basis of the last optimum this instance found
        self._status = None    # its column and row statuses as arrays (HighsBasisStatus values)
        self._pat_key = self._pat = None   # what _verified reads from those statuses alone
        self.reused = 0

    def solve(self, rows, lo, hi, e, f, clo, chi, basis=None):
        """Returns ``(status, t*, HiGHS's word, basis)`` (``t*`` and basis None unless optimal)."""
        nr, nO = rows.shape
        k = e.size
        if basis is not None and basis is self._basis:
            t = self._verified(rows, lo, hi, e, f, clo, chi)
            if t is not None:
                self.reused += 1
                return "optimal", t, "Optimal (the previous frame's basis, verified)", basis
        if self._shape != (nr, nO, k):
            self._shape = (nr, nO, k)
            self._ptr = np.concatenate([np.arange(0, nr * nO, nO), nr * nO + 2 * np.arange(k + 1)]).astype(np.int32)
            self._idx = np.concatenate([np.tile(np.arange(nO), nr),
                                        np.stack([np.arange(k), np.full(k, nO)], 1).ravel()]).astype(np.int32)
            self._cost = np.zeros(nO + 1)
            self._cost[-1] = 1.0
            self._int = np.zeros(nO + 1, dtype=np.int32)   # all continuous
            self._minus = -np.ones(k)
            self._ninf = np.full(k, -np.inf)
        val = np.concatenate([rows.ravel(), np.stack([e, self._minus], 1).ravel()])
        rlo = np.concatenate([lo, self._ninf])
        rhi = np.concatenate([hi, f])
        H = self.highs
        H.clearModel()
        clo_t, chi_t = np.append(clo, -np.inf), np.append(chi, np.inf)     # (t is free)
        H.passModel(nO + 1, nr + k, val.size, 2, 1, 0.0, self._cost, clo_t, chi_t, rlo, rhi, self._ptr, self._idx, val,
                    self._int)
        if basis is not None:
            H.setBasis(basis)
        H.run()
        ms = H.getModelStatus()
        st = HIGHS_STATUS.get(ms.name, "failed")
        if st != "optimal":
            return st, None, H.modelStatusToString(ms), None
        sol = H.getSolution()
        t = float(sol.col_value[-1])
        b = H.getBasis()
        self._basis = b
        self._status = highs_statuses(H, clo_t, chi_t, rlo, rhi, sol)
        self._pat_key = None
        return st, t, H.modelStatusToString(ms), b

    def _verified(self, rows, lo, hi, e, f, clo, chi):
        """``t*`` of this frame at the last optimal basis, or None when that basis is not
        optimal here (or not usable: a status other than at a bound or basic, an infinite
        bound, a singular basis matrix).

        Columns ``(z, t)``; rows: the reduced rows ``R z`` in ``[lo, hi]``, then the muscle
        rows ``e_i z_i - t <= f_i``. At the basis, a nonbasic ``z_i`` sits at the bound
        its status names; a basic ``z_i`` whose muscle row is tight is ``(f_i + t) / e_i``;
        the other basic ``z_i`` (set ``F``) and ``t`` are the unknowns ``u``, fixed by the
        tight reduced rows and the tight muscle rows of nonbasic ``z_i``: one square solve
        ``M u = r``, and ``M^T v = (1, 0, ...)`` for the duals ``v`` of those rows. The basis
        is optimal when every row and bound holds (to :data:`BASIS_TOL`) and every dual and
        reduced cost has the sign of its bound (the multiplier of a row or column whose two
        bounds are equal is free).
        """
        nr, nO = rows.shape
        k = e.size
        pat = self._pattern(nr, k)
        if pat is None or nO != k:
            return None
        zb, tight, tb, F, Mn, Rt, zlow, zup, st = pat
        nt = Rt.size
        if (e[tb] == 0.0).any():
            return None
        z = np.where(zlow, clo, np.where(zup, chi, 0.0))
        z[zb] = 0.0
        beta = np.zeros(k)
        beta[tb] = 1.0 / e[tb]
        z[tb] = f[tb] * beta[tb]                # z = z0 + beta t + (unit columns of F) u_F
        Rr = rows[Rt]
        M = np.zeros((nt + Mn.size, 1 + F.size))
        rhs = np.empty(nt + Mn.size)
        M[:nt, 0] = Rr @ beta
        M[:nt, 1:] = Rr[:, F]
        rhs[:nt] = np.where(st == _B_LOWER, lo[Rt], hi[Rt]) - Rr @ z
        M[nt:, 0] = -1.0
        rhs[nt:] = f[Mn] - e[Mn] * z[Mn]
        if not np.isfinite(rhs).all():
            return None
        try:
            Minv = np.linalg.inv(M)
        except np.linalg.LinAlgError:
            return None
        u = Minv @ rhs
        v = Minv[0]                             # M^T v = (1, 0, ...): the first row of M^-1
        t = float(u[0])
        z += beta * t
        z[F] = u[1:]
        tol = BASIS_TOL
        # primal: the bounds, the reduced rows and the muscle rows, as one violation vector
        sz = 1.0 + np.abs(z)
        r = rows @ z
        sr = 1.0 + np.abs(rows) @ sz
        viol = np.concatenate([(clo - z) / sz, (z - chi) / sz, (lo - r) / sr, (r - hi) / sr,
                               (e * z - t - f) / (1.0 + np.abs(e) * sz + abs(t))])
        if not viol.max() <= tol:               # (NaN fails too)
            return None
        # dual: v = (y on the tight reduced rows, w on the tight rows of nonbasic z)
        y = v[:nt]
        w = np.zeros(k)                          # the muscle rows' duals (0 where not tight)
        w[Mn] = v[nt:]
        Ry = Rr.T @ y                            # R^T y over the columns
        w[tb] = -Ry[tb] / e[tb]
        d = -(e * w + Ry)                        # reduced costs of z (0 for the basic ones)
        dtol = tol * max(1.0, float(np.abs(v).max(initial=0.0)))
        free_r = lo[Rt] == hi[Rt]                # an equality row's multiplier is free
        free_z = clo == chi
        bad = np.concatenate([
            w[tight],                                                        # rows at upper: <= 0
            np.where(free_r, 0.0, np.where(st == _B_LOWER, -y, np.where(st == _B_UPPER, y, np.abs(y)))),
            np.abs(d[zb]) / (1.0 + np.abs(e[zb])),                            # accuracy of the solve
            np.where(zb | free_z, 0.0, np.where(zlow, -d, np.where(zup, d, np.abs(d))))])
        if not bad.max(initial=0.0) <= dtol:
            return None
        return t

    def _pattern(self, nr, k):
        """What :meth:`_verified` reads from the basis's statuses alone (computed once per
        basis, for every frame it is tried on), or None if the basis cannot be used here."""
        key = (nr, k)                            # (reset whenever the statuses change)
        if self._pat_key == key:
            return self._pat
        self._pat_key, self._pat = key, None
        cs, rs = self._status
        if cs.size != k + 1 or rs.size != nr + k or cs[k] != _B_BASIC:
            return None
        zs, rr, mr = cs[:k], rs[:nr], rs[nr:]
        # (ndarray methods, not np.any: on arrays this small the function wrappers cost more
        # than the work)
        if (zs == _B_NONBASIC).any() or (rr == _B_NONBASIC).any() or ((mr != _B_BASIC) & (mr != _B_UPPER)).any():
            return None
        zb = zs == _B_BASIC
        tight = mr == _B_UPPER                  # e_i z_i - t = f_i
        tb = zb & tight                         # z_i = (f_i + t) / e_i
        F = np.flatnonzero(zb & ~tight)         # free unknowns beside t
        Mn = np.flatnonzero(~zb & tight)        # fix t through a z_i at its bound
        Rt = np.flatnonzero(rr != _B_BASIC)     # tight reduced rows
        if Rt.size + Mn.size != 1 + F.size:
            return None
        self._pat = (zb, tight, tb, F, Mn, Rt, zs == _B_LOWER, zs == _B_UPPER, rr[Rt])
        return self._pat


class DaqpCompiled:
    """A ``daqp.Model`` set up once per structure; each frame ``update()`` + ``solve()``.

    The working set is not carried over implicitly: each solve sets the DAQP ``sense``
    flags explicitly, cold (only the equalities) or from ``warm.extras["daqp_sense"]``.
    """

    def __init__(self, std, criterion, options=None):
        opts = dict(DEFAULTS)
        opts.update(options or {})
        self.red = red = Reduced(std, int(opts.pop("n_facets", 32)))
        opts.pop("farkas", None)                         # (the batched path's)
        self.criterion = criterion
        self.highs = self.lp = None
        if std.two_stage:
            if std.z_idx.size:
                raise ValueError("daqp backend: minmax with reserves is not supported")
            self.lp = MinmaxLP()
            self.highs = self.lp.highs
        self.cubic = std.power == 3
        if self.cubic and std.z_idx.size:
            raise ValueError("daqp backend: the cubed criterion with reserves is not supported")
        self.sense0 = np.zeros(red.nO + red.nrows, dtype=np.int32)
        self.sense0[red.nO: red.nO + red.neq] = _EQ
        self.H = np.zeros((red.nO, red.nO))
        self.diag = np.arange(red.nO)
        self.model = daqp.Model()
        nr = red.nrows
        self.model.setup((2.0 if self.cubic else 1.0) * np.eye(red.nO), np.zeros(red.nO), np.zeros((nr, red.nO)),
                         np.ones(red.nO + nr), -np.ones(red.nO + nr), self.sense0.copy())
        self.model.settings = opts

    def _hessian(self, std):
        k = self.red.k
        H = self.H
        H[self.diag[:k], self.diag[:k]] = 2.0 * std.c * std.c
        H[self.diag[k:], self.diag[k:]] = 2.0 * std.q
        f = np.zeros(self.red.nO)
        f[:k] = -2.0 * std.c * std.d
        return H, f

    def _stage1(self, std, rows, lo, hi, basis=None):
        """Stage 1 of min-max on the reduced rows (:class:`MinmaxLP`)."""
        red = self.red
        return self.lp.solve(rows, lo, hi, std.e, std.f, std.lb[red.O], std.ub[red.O], basis)

    def solve(self, std, warm=None):
        t0 = time.perf_counter()
        red = self.red
        out = red.reduce(std)
        if out is None:
            return RawResult("failed", None, 0, time.perf_counter() - t0,
                             "reaction columns of A_eq are rank-deficient; cannot eliminate")
        if isinstance(out, str):
            return RawResult("infeasible", None, 0, time.perf_counter() - t0,
                             "a reduced constraint without variables is violated")
        rows, lo, hi, r0, K = out
        H, f = self._hessian(std)
        nO = red.nO
        bu = np.empty(nO + red.nrows)
        bl = np.empty(nO + red.nrows)
        bu[:nO] = std.ub[red.O]
        bl[:nO] = std.lb[red.O]
        bu[nO:] = hi
        bl[nO:] = lo
        extras = {}
        if self.highs is not None:
            basis = None if warm is None or not warm.extras else warm.extras.get("highs_basis")
            st, tstar, raw, basis = self._stage1(std, rows, lo, hi, basis)
            if st != "optimal":
                return RawResult(st, None, 0, time.perf_counter() - t0, "stage1: " + raw)
            extras["t_star"] = tstar
            extras["highs_basis"] = basis
            tb = tstar + abs(tstar) * MINMAX_REL_SLACK + MINMAX_ABS_SLACK
            with np.errstate(divide="ignore"):
                cap = np.where(std.e > 0, (std.f + tb) / std.e, np.inf)
            bu[: red.k] = np.minimum(bu[: red.k], cap)
        ws = None if warm is None or not warm.extras else warm.extras.get("daqp_sense")
        sense = self.sense0 if ws is None or ws.shape != self.sense0.shape else self.sense0 | ws
        if self.cubic:
            # in z = c y (DAQP's Hessian stays 2 I): the SQP of cubic_sqp
            k, c = red.k, std.c
            bu[:k] *= c
            bl[:k] *= c
            np.maximum(bl[:k], std.d, out=bl[:k])
            a0 = None if warm is None or not warm.extras else warm.extras.get("sqp_a")
            if a0 is not None and a0.shape != std.d.shape:
                a0 = None
            z, flag, it, lam, steps = cubic_sqp(self.model.update, self.model.solve, rows / c, bl, bu, std.d,
                                                self.sense0, sense, a0)
            x = None if z is None else z / c
            if z is not None:
                extras["sqp_a"] = np.maximum(z - std.d, 0.0)
            info = {"iterations": it, "lam": lam}
            raw = (f"cubic SQP did not converge in {SQP_MAXIT} steps" if flag == 0
                   else f"daqp exitflag {flag} (SQP, {steps} steps)")
        else:
            self.model.update(H=H, f=f, A=rows, bupper=bu, blower=bl, sense=sense)
            x, fval, flag, info = self.model.solve()
            raw = f"daqp exitflag {flag}"
        status = STATUS.get(int(flag), "failed")
        if status != "optimal":
            return RawResult(status, None, int(info.get("iterations", 0)),
                             time.perf_counter() - t0, raw, extras)
        act, _ = _sense_of(np.asarray(info["lam"]), self.sense0)
        act[nO: nO + red.neq] = 0
        extras["daqp_sense"] = act
        y = red.full(std, np.asarray(x), r0, K)
        extras["y"] = y
        return RawResult("optimal", y, int(info.get("iterations", 0)),
                         time.perf_counter() - t0, raw, extras)


def build(std, criterion, options=None):
    return DaqpCompiled(std, criterion, options)


# --------------------------------------------------------------------------- batched
def polygon(n_facets: int):
    """Inscribed polygon coefficients: facet k is cos a_k u1 + sin a_k u2 <= cos(pi/N) w
    (the rows of :func:`musclefit.optim.cone_to_polygon`, in the same order)."""
    a = 2.0 * np.pi * np.arange(n_facets) / n_facets
    return np.cos(a), np.sin(a), math.cos(math.pi / n_facets)


def solve_many(batch, crit, options=None, warm=None):
    """The batched fast path: N frames of one structure set up at once, then per frame
    one ``daqp.Model`` update + solve, warm-started from the previous frame's active set.

    The per-frame path spends most of a frame's 0.2 to 0.4 ms in Python and small LAPACK
    calls (the standard form, the QR elimination of the reactions, the polygon rows); here
    those are done in stacked numpy operations (stacked QR, ``solve``, ``matmul``) on
    blocks of :data:`BLOCK` frames, each block's frames solved right after it is set up
    so its arrays are still in cache. The maths is :class:`Reduced`'s: with the reactions
    ``r`` eliminated through ``A_E = Q R``,

    .. math::
        r = r_0 - K y,\\quad Q_2^T A_O\\, y = Q_2^T b,\\quad lb_E \\le r_0 - K y \\le ub_E,\\quad
        G_E (r_0 - K y) \\le 0 \\ \\text{(cone polygon)},

    a strictly convex QP in the muscle tensions ``y``; in the scaled variables ``z = c y``
    its Hessian is ``2 I`` for every frame, so DAQP never refactors it. The scaling is
    applied to the columns of ``A_O`` before the elimination, so that ``K`` and the rows
    built from it come out scaled; ``b`` rides along as one more column, so one product
    ``R_1^{-1} Q_1^T [A_O / c, b]`` gives ``K / c`` and ``r_0``. The polygon rows are
    ``-P (C_g K_g)`` with ``P`` the facets' coefficients on the cone's three rows ``C_g``
    and ``K_g`` the rows of ``K`` of the cone's variables (no (N, facets, reactions)
    array). The frames start cold at the first (``warm`` is not used: results do not
    depend on where a chunk starts).

    The cubed criterion (``CONE`` kind, power 3) runs :func:`cubic_sqp` per frame on the
    same rows and bounds (its floor ``z >= d``), warm-started from the previous frame's
    activations; a frame whose SQP does not converge is handed back.

    Min-max (``LP+QP`` kind): per frame, stage 1 by :class:`MinmaxLP` in the scaled
    variables (rows ``(e_i / c_i) z_i - t <= f_i``), warm-started from the previous frame's
    basis, then the QP with the caps ``z_i <= c_i (f_i + t_b) / e_i``; an LP that is not
    optimal hands the frame back (``"stage1: ..."``). ``extras["t_star"]`` as per frame.

    Infeasible frames: after a frame DAQP (or the LP stage) found infeasible, its Farkas
    multiplier (:func:`farkas_multiplier`: one small QP in DAQP over the reduced equations
    and reaction-bound rows) is tried on the next frames first (:func:`farkas_bound`, one
    product with those rows); a frame it proves infeasible is not given to DAQP, whose
    infeasibility detection starts cold and took about 70 iterations (0.35 ms) a frame.
    Both ways end in the same status (the proof holds for a relaxation of the frame, with a
    margin for DAQP's tolerance), and the front door confirms every infeasible frame by its
    gap as before. Measured on ABD01 with seed 001's parameters and ``--passive``
    (``benchmarks/bench_gap.py``): 577 of 585 infeasible frames proven so, 0.046 against
    0.35 ms a frame (mean), the same statuses and forces. Option ``farkas=False`` turns it
    off.

    Declines (returns None) for muscles not first in ``x``, a cone on muscle variables or
    more reactions than equations. Rank-deficient reaction columns and
    non-optimal DAQP exits are handed back (``raw_status`` says why). Options: ``n_facets``
    (default 32), ``farkas`` (default True) and DAQP settings.
    """
    cubic = crit.kind == CONE and crit.power == 3
    two = crit.kind == LP_QP
    if crit.kind != QP and not cubic and not two:
        return None
    A, b, lb, ub = batch.A, batch.b, batch.lb, batch.ub
    t0 = time.perf_counter()
    N, m, n = A.shape
    k = batch.muscle_idx.size
    cone = batch.cone
    if not np.array_equal(batch.muscle_idx, np.arange(k)) or n - k > m or N == 0:
        return None
    if cone is not None and np.any(batch.cone_idx < k):
        return None
    opts = dict(DEFAULTS)
    opts.update(options or {})
    n_facets = int(opts.pop("n_facets", 32))
    prove = bool(opts.pop("farkas", True))
    ptol = float(opts.get("primal_tol", DEFAULTS["primal_tol"]))
    scale, passive = batch.scale, batch.passive
    nE = n - k
    neq = m - nE
    c, d = crit.coefficients_of(scale, passive, batch.pcsa, batch.weight_vector())
    kappa = np.mean(c, axis=1) * np.mean(scale, axis=1)  # conditioning only: argmin unchanged
    c = c / kappa[:, None]
    dz = d / kappa[:, None]                              # d in the scaled variables z = c y
    f = -2.0 * dz                                        # the linear term -2 d
    if two:  # min-max's stage 1, e_i y_i - f_i <= t, in z: (e_i / c_i) z_i - f_i <= t
        e1, f1 = crit.stage1_of(scale, passive, batch.pcsa, batch.weight_vector())
        ez = e1 / c
        lp, basis = MinmaxLP(), None
        tstar = np.full(N, np.nan)
        lp_word: dict = {}
    lbE, ubE = lb[:, k:], ub[:, k:]
    jr = np.flatnonzero(np.isfinite(lbE[0]) | np.isfinite(ubE[0]))
    nj = jr.size
    j1 = neq + nj                                        # reduced rows: [eq | jr | polygon]
    nr = j1 + (n_facets if cone is not None else 0)
    if cone is not None:
        ca_, sa_, rho = polygon(n_facets)
        negP = np.stack([np.full(n_facets, rho), -ca_, -sa_], axis=1)  # -(facets on C's rows)
        gE = batch.cone_idx - k
    # DAQP's data for the frames of one block (bounds: the k simple bounds of z, then the rows)
    B = min(BLOCK, N)
    rows = np.empty((B, nr, k))
    bu = np.empty((B, k + nr))
    bl = np.empty((B, k + nr))
    bl[:, k + j1:] = -np.inf                             # polygon rows are one-sided
    X = np.empty((B, m, k + 1))                          # [A_O / c, b] of the block's frames
    eye = np.eye(nE)

    sense0 = np.zeros(k + nr, dtype=np.int32)
    sense0[k:k + neq] = _EQ
    model = daqp.Model()
    update, solve, clock = model.update, model.solve, time.perf_counter
    x_out = np.full((N, n), np.nan)
    act = np.zeros((N, k + nr), dtype=np.int32)          # the active sets, for the extras
    iters = np.zeros(N, dtype=int)
    steps = np.zeros(N, dtype=int)                       # SQP steps (cubed criterion)
    flags = np.zeros(N, dtype=int)
    times = np.zeros(N)
    rank_ok = np.zeros(N, dtype=bool)
    sense = sense0
    a_prev = None                                        # the cubed criterion's last activations (z units)
    # the Farkas multiplier of the last infeasible frame (its equations' part in the equations'
    # space, so that it carries over to the next frame's reduction), and the frames it proved
    cert = None
    proven = []
    loop = 0.0
    for s0 in range(0, N, B):
        s1 = min(s0 + B, N)
        nb = s1 - s0
        cb = c[s0:s1]
        Q, R = np.linalg.qr(A[s0:s1, :, k:], mode="complete")  # (nb, m, m), (nb, m, nE)
        R1 = R[:, :nE, :]
        dg = np.abs(np.diagonal(R1, axis1=1, axis2=2))
        ok = dg.min(axis=1, initial=np.inf) > 1e-10 * np.maximum(dg.max(axis=1, initial=0.0), 1e-300)
        rank_ok[s0:s1] = ok
        # W1 [A_O / c, b] = [K / c, r0] with W1 = R1^-1 Q1^T (back substitution, all frames
        # of the block at once: one LAPACK solve per frame cost 9 us in call overhead)
        R1 = np.where(ok[:, None, None], R1, eye)
        W1 = np.swapaxes(Q[:, :, :nE], 1, 2).copy()
        for j in range(nE - 1, -1, -1):
            if j < nE - 1:
                W1[:, j] -= np.matmul(R1[:, j, None, j + 1:], W1[:, j + 1:])[:, 0]
            W1[:, j] /= R1[:, j, j, None]
        Xb = X[:nb]
        AO = np.ascontiguousarray(A[s0:s1, :, :k])     # (contiguous: einsum below 1.5x faster)
        np.multiply(AO, 1.0 / cb[:, None, :], out=Xb[:, :, :k])
        Xb[:, :, k] = b[s0:s1]
        # matmul, not einsum: faster with one thread (and these products are far below
        # OpenBLAS's size for using more than one thread)
        Kr = np.matmul(W1, Xb)
        K, r0 = Kr[:, :, :k], Kr[:, :, k]                # scaled K (K / c) and r0
        rb, ub_, lb_ = rows[:nb], bu[:nb], bl[:nb]
        # The equalities Q2^T A_O y = Q2^T b: einsum, then the division by c, as before. These
        # rows cancel (Q2 is orthogonal to A_E), so their rounding matters: the different
        # summation order of a BLAS product moved some answers by up to 5e-10 N.
        Q2T = np.ascontiguousarray(np.swapaxes(Q[:, :, nE:], 1, 2))  # (contiguous: einsum 2x faster)
        eq = np.einsum("nqm,nmk->nqk", Q2T, AO, out=rb[:, :neq])
        eq /= cb[:, None, :]
        ub_[:, k:k + neq] = lb_[:, k:k + neq] = np.einsum("nqm,nm->nq", Q2T, b[s0:s1])
        if nj:
            np.negative(K[:, jr], out=rb[:, neq:j1])
            r0j = r0[:, jr]
            np.subtract(lbE[s0:s1, jr], r0j, out=lb_[:, k + neq:k + j1])
            np.subtract(ubE[s0:s1, jr], r0j, out=ub_[:, k + neq:k + j1])
        if cone is not None:
            Cb = cone[s0:s1]
            rb[:, j1:] = np.matmul(negP, np.matmul(Cb, K[:, gE]))   # -P (C_g K_g)
            ub_[:, k + j1:] = np.matmul(np.matmul(Cb, r0[:, gE, None])[:, :, 0], negP.T)
        np.multiply(ub[s0:s1, :k], cb, out=ub_[:, :k])
        np.multiply(lb[s0:s1, :k], cb, out=lb_[:, :k])
        if cubic:                                        # the cube is convex for z >= d only
            np.maximum(lb_[:, :k], dz[s0:s1], out=lb_[:, :k])
        if s0 == 0:
            model.setup(2.0 * np.eye(k), f[0], rows[0], bu[0], bl[0], sense0.copy())
            model.settings = opts
        def proof_rows(i):
            # the rows of a Farkas proof: the equations and the reaction bounds (the polygon
            # rows are left out: the multiplier's QP is 4x smaller, and they proved no more frames)
            return rb[i, :j1], lb_[i, k:k + j1], ub_[i, k:k + j1], lb_[i, :k], ub_[i, :k]

        t1 = clock()
        for i in range(nb):
            g = s0 + i
            if not ok[i]:
                continue
            t2 = clock()
            if cert is not None:
                if farkas_proves(np.concatenate([Q2T[i] @ cert[0], cert[1]]), *proof_rows(i), ptol):
                    # infeasible, proven by the last infeasible frame's multiplier: DAQP is not run
                    # (its infeasibility detection took about 70 iterations, 0.24-0.35 ms, a frame)
                    flags[g] = -1
                    proven.append(g)
                    times[g] = clock() - t2
                    continue
            if cubic:
                x, flag, iters[g], lam, steps[g] = cubic_sqp(update, solve, rb[i], lb_[i], ub_[i], dz[g],
                                                             sense0, sense, a_prev)
                info = {"lam": lam}
                a_prev = None if x is None else np.maximum(x - dz[g], 0.0)
            elif two:
                st, ts, word, basis = lp.solve(rb[i], lb_[i, k:], ub_[i, k:], ez[g], f1[g], lb_[i, :k], ub_[i, :k],
                                               basis)
                if st != "optimal":
                    flags[g] = -1 if st == "infeasible" else _LP_FAILED
                    lp_word[g] = "stage1: " + word
                    if prove and st == "infeasible":
                        cert = _multiplier(Q2T[i], *proof_rows(i))
                    times[g] = clock() - t2
                    sense = sense0
                    continue
                tstar[g] = ts
                tb = ts + abs(ts) * MINMAX_REL_SLACK + MINMAX_ABS_SLACK
                with np.errstate(divide="ignore", invalid="ignore"):
                    cap = np.where(e1[g] > 0, c[g] * (f1[g] + tb) / e1[g], np.inf)
                bu2 = ub_[i].copy()
                np.minimum(bu2[:k], cap, out=bu2[:k])
                update(f=f[g], A=rb[i], bupper=bu2, blower=lb_[i], sense=sense)
                x, _, flag, info = solve()
                iters[g] = info.get("iterations", 0)
            else:
                update(f=f[g], A=rb[i], bupper=ub_[i], blower=lb_[i], sense=sense)
                x, _, flag, info = solve()
                iters[g] = info.get("iterations", 0)
            times[g] = clock() - t2
            flags[g] = flag
            if flag == 1:
                x_out[g, :k] = x
                lam = info["lam"]
                a = act[g]
                a[...] = lam > 0.0                       # sense bits: 1 upper, 3 lower active
                a[lam < 0.0] = _ACTIVE | _LOWER
                sense = np.maximum(a, sense0)            # = sense0 | a with a's equalities off
                cert = None
            else:
                sense = sense0
                if prove and flag == -1:
                    cert = _multiplier(Q2T[i], *proof_rows(i))
                    times[g] = clock() - t2
        t2 = clock()
        loop += t2 - t1
        # y = z / c and the reactions r = r0 - K y = r0 - (K / c) z
        zb = x_out[s0:s1, :k]
        x_out[s0:s1, k:] = r0 - np.matmul(K, zb[:, :, None])[:, :, 0]
        zb /= cb
        loop -= clock() - t2                             # (this part is set-up time)
    act[:, k:k + neq] = 0
    optimal = flags == 1
    status = np.full(N, "failed", dtype=object)
    raw_status = np.full(N, "reaction columns rank-deficient", dtype=object)
    for fl in np.unique(flags[rank_ok]):
        sel = rank_ok & (flags == fl)
        status[sel] = STATUS.get(int(fl), "failed")
        raw_status[sel] = (f"cubic SQP did not converge in {SQP_MAXIT} steps" if cubic and fl == 0
                           else f"daqp exitflag {int(fl)}")
    if cubic:
        raw_status[optimal] = [f"daqp exitflag 1 (SQP, {int(n)} steps)" for n in steps[optimal]]
    extras = [{"daqp_sense": act[g]} if optimal[g] else {} for g in range(N)]
    for g in proven:
        raw_status[g] = "infeasible by an earlier frame's Farkas certificate (daqp not run)"
    if two:
        for g, word in lp_word.items():          # (a proven frame's LP did not run)
            raw_status[g] = word
        for g in np.flatnonzero(optimal):
            extras[g]["t_star"] = float(tstar[g])
    setup = time.perf_counter() - t0 - loop
    return RawBatch(status, x_out, iters, times, raw_status, setup, extras)
