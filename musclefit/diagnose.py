"""Why a frame is infeasible, and what would make it feasible.

For a frame whose equilibrium the muscles cannot carry within their bounds, three things a
user can act on:

1. **The strength it lacks**: the smallest uniform factor ``s`` on every element's active
   strength that makes the frame feasible, from one linear programme::

       min s   s.t.   A x = b,   lb <= x <= ub (reactions, contacts),
                      p_i <= x_i <= p_i + s a_i (muscle i: passive force p_i, active range a_i),
                      G x <= h (the GH stability cone as its inscribed polygon),  s >= 0

   ``s`` > 1 says how much stronger the muscles must be (``inf`` when no strength suffices:
   then a kinematic constraint, such as the GH stability cone or a contact that can only
   push, cannot be met, and ``limiting`` says which).
2. **The equations that cannot be balanced** at the muscles' real strength: the residuals of
   the least-squares point the solver front door already computes (``gap_vector``).
3. **The elements at their limit**: those at ``p_i + s a_i`` in the LP's answer, grouped by
   muscle group (the muscles that ran out).

HiGHS solves the LP (:class:`DiagnosisLP`, warm-started from the previous infeasible frame's
basis), unless that basis, verified on this frame first (:func:`_strength_vertex`), is still
optimal. Measured on ABD01 with seed 001's parameters and ``--passive`` (585 infeasible
frames, ``benchmarks/bench_gap.py``): the basis held on 408; a diagnosis took 0.37 ms
(median; mean 0.63 ms) against 0.76 ms (mean 0.84 ms) with HiGHS on every frame, the same
note on all 585.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

#: Elements within this fraction of their active range of the limit count as "at the limit".
AT_LIMIT_TOL = 1e-6
#: Gap residuals below this (N or N m) are not reported as unbalanced.
GAP_TOL = 1e-6


@dataclass(frozen=True)
class Diagnosis:
    """Why one frame is infeasible (see the module docstring)."""

    strength_factor: float  # smallest uniform factor on the active strength (inf: none suffices)
    unbalanced: tuple[tuple[str, float], ...]  # (equation, residual N or N m) at real strength, largest first
    at_limit: dict[str, tuple[int, int]] = field(default_factory=dict)  # group -> (elements at limit, elements)
    limiting: str = ""  # when no strength suffices: which constraint cannot be met

    def note(self) -> str:
        """One line for the results' ``note`` column."""
        parts = []
        if math.isfinite(self.strength_factor):
            parts.append(f"needs {self.strength_factor:.2f}x the muscles' strength")
        else:
            parts.append(f"no muscle strength suffices ({self.limiting})")
        if self.unbalanced:
            parts.append("unbalanced: " + ", ".join(f"{e} {v:.3g} {'N m' if '.moment' in e else 'N'}"
                                                    for e, v in self.unbalanced[:3]))
        if self.at_limit:
            top = sorted(self.at_limit.items(), key=lambda kv: -kv[1][0] / kv[1][1])[:4]
            parts.append("at their limit: " + ", ".join(f"{g} {a}/{n}" for g, (a, n) in top))
        return "; ".join(parts)


class DiagnosisLP:
    """The strength LP of :func:`diagnose` in one HiGHS instance, re-used frame after frame.

    Each frame's LP is passed whole (its numbers change) and started from the previous
    frame's optimal basis when the sizes match: consecutive infeasible frames are close, so
    the simplex needs a few iterations instead of a cold solve. Before HiGHS runs, that
    basis is tried on the new frame by :func:`diagnose` (:func:`_strength_vertex`): when it
    is still optimal, its vertex is the answer, the one HiGHS's warm start would begin from
    and stop at, without building the LP or setting the model up (``reused`` counts those
    frames).
    Measured on ABD01 with seed 001's parameters and ``--passive`` (585 infeasible frames,
    under cProfile): 1.1 ms a frame with HiGHS on every frame, against 9.8 ms through
    ``scipy.optimize.linprog`` (its checks, conversions and a cold start).
    ``s*`` is unique; where the LP is degenerate the vertex, and so which elements are "at
    their limit", may depend on the start.
    """

    def __init__(self):
        import highspy

        from .optim.backends.daqp_ import _quiet_highs
        self._hs = highspy
        self.h = _quiet_highs(highspy)
        self.h.setOptionValue("presolve", "off")   # it would discard the warm basis
        self.basis = None
        self.shape = None
        self._status = None
        self._pat = None        # what _strength_vertex reads from the statuses alone
        self.reused = 0

    def solve(self, c, A_ub, b_ub, A_eq, b_eq, lo, hi):
        """``min c x  s.t.  A_ub x <= b_ub,  A_eq x = b_eq,  lo <= x <= hi``, by HiGHS from
        the last optimal basis when the sizes match.

        Returns ``(status, x)``: status 0 optimal, 2 infeasible, 4 other (as linprog).
        """
        A = np.vstack([A_ub, A_eq])
        rlo = np.concatenate([np.full(A_ub.shape[0], -np.inf), b_eq])
        rhi = np.concatenate([b_ub, b_eq])
        nz = A != 0.0
        idx = np.nonzero(nz)[1].astype(np.int32)
        ptr = np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int32)
        val = A[nz]
        ncol, nrow = A.shape[1], A.shape[0]
        h = self.h
        h.clearModel()
        h.passModel(ncol, nrow, val.size, 2, 1, 0.0, c, lo, hi, rlo, rhi, ptr, idx, val,
                    np.zeros(ncol, dtype=np.int32))
        if self.basis is not None and self.shape == A.shape:
            h.setBasis(self.basis)
        h.run()
        ms = h.getModelStatus().name
        if ms == "kOptimal":
            from .optim.backends.daqp_ import highs_statuses

            self.basis, self.shape = h.getBasis(), A.shape
            sol = h.getSolution()
            self._status, self._pat = highs_statuses(h, lo, hi, rlo, rhi, sol), None
            return 0, np.asarray(sol.col_value)
        self.basis = self._status = self._pat = None
        return (2 if ms == "kInfeasible" else 4), None


#: Primal and dual feasibility tolerance (relative) of a re-used basis (HiGHS's own are 1e-7).
BASIS_TOL = 1e-9
_LOWER, _BASIC, _UPPER, _ZERO, _NONBASIC = 0, 1, 2, 3, 4   # HighsBasisStatus values


def _strength_vertex(lp, A, b, Gp, hp, mi, a, p, lo, hi, tol=BASIS_TOL):
    """The vertex ``(x, s)`` of ``lp``'s last optimal basis on this frame's strength LP if
    that basis is optimal here (counted in ``lp.reused``), else None (also when it is not usable: another shape, a
    status other than basic or at a bound, an infinite bound where a variable sits, a
    singular system).

    The LP (as :func:`diagnose` passes it to HiGHS): columns ``(x, s)``, objective ``s``;
    rows, in order, the strength rows ``x_i - a_i s <= p_i`` of the muscle columns ``mi``,
    the polygon rows ``Gp x <= hp``, the equilibrium ``A x = b``; bounds ``lo``, ``hi``. It
    is read in that structure, without the dense matrix. At the basis, a nonbasic column
    sits at the bound its status names; a basic muscle whose strength row is tight is
    ``p_i + a_i s`` (eliminated, so that the system stays small); the other basic columns
    and ``s`` (if basic) are the unknowns ``u``, fixed by the other tight rows: one square
    solve ``M u = r``, and ``M^T v = (0, ..., 1)`` for their duals. Optimal when every row
    and bound holds and every dual and reduced cost has its sign (``<= 0`` for a row at its
    upper bound; free for an equality; a column's at its bound side), all to ``tol``.
    """
    m, n = A.shape
    k, P = mi.size, Gp.shape[0]
    if lp._status is None or lp.shape != (k + P + m, n + 1):
        return None
    pat = _vertex_pattern(lp, mi, k, P, n)
    if pat is None:
        return None
    cb, clow, cup, tbm, tcol, U, sb, Tm, Tp, Te, nT, tm_rows, tm_cols = pat
    z = np.where(clow, lo, np.where(cup, hi, 0.0))
    z[cb] = 0.0
    z[tcol] = lo[tcol]                          # x_i = p_i + a_i s (lo of a muscle is p_i)
    if not np.isfinite(z).all():
        return None
    bx = np.zeros(n)                            # x = z + b_x s + (unit columns of U) u
    bx[tcol] = a[tbm]
    # the tight rows' x-coefficients R (rows Te of A, Tp of Gp, unit rows of Tm) and s-coefficients
    R = np.zeros((nT, n))
    R[:Te.size] = A[Te]
    R[Te.size:Te.size + Tp.size] = Gp[Tp]
    R[tm_rows, tm_cols] = 1.0
    rs_s = np.zeros(nT)
    rs_s[Te.size + Tp.size:] = -a[Tm]
    bound = np.concatenate([b[Te], hp[Tp], p[Tm]])
    M = np.empty((nT, U.size + sb))
    M[:, :U.size] = R[:, U]
    if sb:
        M[:, -1] = R @ bx + rs_s
    try:
        Minv = np.linalg.inv(M) if nT else np.zeros((0, 0))
    except np.linalg.LinAlgError:
        return None
    u = Minv @ (bound - R @ z[:n] - rs_s * z[n])
    x = z.copy()
    x[U] = u[:U.size]
    if sb:
        x[n] = u[-1]
        x[:n] += bx * u[-1]
        v = Minv[-1]                            # M^T v = (0, ..., 0, 1): the last row of M^-1
    else:
        v = np.zeros(nT)                        # s does not move: the duals are 0
    xs, xx = float(x[n]), x[:n]
    # primal: bounds, equilibrium, polygon rows, strength rows
    sx = 1.0 + np.abs(x)
    sxx = sx[:n]
    viol = np.concatenate([(lo - x) / sx, (x - hi) / sx,
                           np.abs(A @ xx - b) / (1.0 + np.abs(A) @ sxx),
                           (Gp @ xx - hp) / (1.0 + np.abs(Gp) @ sxx),
                           (xx[mi] - a * xs - p) / (1.0 + sxx[mi] + a * sx[n])])
    if not viol.max(initial=-np.inf) <= tol:  # (NaN fails too)
        return None
    # duals: v on the tight rows; an eliminated row's makes its muscle's reduced cost 0
    Rv = R.T @ v
    ye = -Rv[tcol]
    d = -Rv                                     # reduced costs of x: c_x - (rows' duals)^T A_x
    d[tcol] += -ye
    d_s = 1.0 - float(rs_s @ v) + float(a[tbm] @ ye)
    dall = np.append(d, d_s)
    dtol = tol * max(1.0, float(np.abs(v).max(initial=0.0)), float(np.abs(ye).max(initial=0.0)))
    col_bad = np.where(lo == hi, 0.0, np.where(cb, np.abs(dall), np.where(clow, -dall, np.where(
        cup, dall, np.abs(dall)))))
    row_bad = np.concatenate([v[Te.size:], ye])  # strength and polygon rows at their upper bound: <= 0
    if not max(col_bad.max(initial=0.0), row_bad.max(initial=0.0)) <= dtol:
        return None
    lp.reused += 1
    return x


def _vertex_pattern(lp, mi, k, P, n):
    """What :func:`_strength_vertex` reads from ``lp``'s basis statuses alone (once per
    basis, for every frame it is tried on; reset when HiGHS gives a new basis), or None if
    that basis cannot be used."""
    key = (k, P, n)
    hit = lp._pat
    if hit is not None and hit[0] == key and np.array_equal(hit[1], mi):
        return hit[2]
    cs, rs = lp._status
    pat = None
    if not ((rs == _NONBASIC).any() or (rs == _ZERO).any() or (cs == _NONBASIC).any()):
        rm, rp, re = rs[:k], rs[k:k + P], rs[k + P:]
        cb = cs == _BASIC
        tbm = cb[mi] & (rm == _UPPER)               # basic muscles on their tight strength row
        tcol = mi[tbm]
        ux = cb[:n].copy()
        ux[tcol] = False
        U = np.flatnonzero(ux)                      # the unknown x (and s, last, if basic)
        sb = bool(cb[n])
        Tm = np.flatnonzero((rm == _UPPER) & ~tbm)  # tight strength rows of muscles at their bound
        Tp = np.flatnonzero(rp == _UPPER)
        Te = np.flatnonzero(re != _BASIC)
        nT = Te.size + Tp.size + Tm.size
        if nT == U.size + sb and not ((rp == _LOWER).any() or (rm == _LOWER).any()):
            pat = (cb, cs == _LOWER, cs == _UPPER, tbm, tcol, U, sb, Tm, Tp, Te, nT,
                   Te.size + Tp.size + np.arange(Tm.size), mi[Tm])
    lp._pat = (key, mi.copy(), pat)
    return pat


def _strength_rows(mi, a, n):
    """The strength rows ``x_i - a_i s`` over the columns ``(x, s)``."""
    M = np.zeros((mi.size, n + 1))
    M[np.arange(mi.size), mi] = 1.0
    M[:, n] = -a
    return M


_GROUPS: dict = {}


def _group_arrays(groups):
    """(names, flat element indices, group of each, sizes) of a group mapping, cached."""
    hit = _GROUPS.get(id(groups))
    if hit is not None and hit[0] is groups and hit[1] == len(groups):
        return hit[2]
    names = list(groups)
    flat = np.array([i for g in names for i in groups[g]], dtype=np.intp)
    gid = np.repeat(np.arange(len(names)), [len(groups[g]) for g in names])
    sizes = np.array([len(groups[g]) for g in names], dtype=np.intp)
    out = (names, flat, gid, sizes)
    if len(_GROUPS) > 16:
        _GROUPS.clear()
    _GROUPS[id(groups)] = (groups, len(groups), out)
    return out


def diagnose(problem, groups: dict[str, tuple[int, ...]], gap_vector: np.ndarray | None = None,
             n_facets: int = 32, lp: DiagnosisLP | None = None) -> Diagnosis:
    """Diagnose one infeasible frame.

    Parameters
    ----------
    problem : musclefit.optim.Problem
        The frame's problem (muscle variables ``problem.muscle_idx``).
    groups : dict
        Muscle group -> indices into the muscle variables.
    gap_vector : (m,) array, optional
        ``A x_ls - b`` of the least-squares point (``Solution.extras["gap_vector"]``).
    lp : DiagnosisLP, optional
        A HiGHS instance to re-use (warm-started from its last frame); a new one if None.
    """
    from .optim.gap import by_size
    from .optim.problem import cone_to_polygon

    lp = DiagnosisLP() if lp is None else lp
    A, b = np.asarray(problem.A_eq, float), np.asarray(problem.b_eq, float)
    m, n = A.shape
    mi = np.asarray(problem.muscle_idx)
    p = np.asarray(problem.passive, float)
    a = np.asarray(problem.scale, float)
    # variables (x, s); muscles: x_i - a_i s <= p_i, x_i >= p_i (their lower bound)
    lb, ub = np.array(problem.lb, float), np.array(problem.ub, float)
    polys = []
    for C in problem.cones:
        G, h = cone_to_polygon(np.asarray(C, float), n_facets, inscribed=True)
        polys.append((G, h))
    if problem.G is not None:
        polys.append((np.asarray(problem.G, float), np.asarray(problem.h, float)))
    Gp = np.vstack([G for G, _ in polys]) if polys else np.zeros((0, n))
    hp = np.concatenate([h for _, h in polys]) if polys else np.zeros(0)
    ub_x = ub.copy()
    ub_x[mi] = np.inf  # the muscles' upper bound is the strength row above
    lo = np.append(lb, 0.0)
    hi = np.append(ub_x, np.inf)
    xs = _strength_vertex(lp, A, b, Gp, hp, mi, a, p, lo, hi)
    status = 0
    if xs is None:                   # the last basis is not optimal here: HiGHS, the LP whole
        c = np.zeros(n + 1)
        c[n] = 1.0
        A_eq = np.hstack([A, np.zeros((m, 1))])
        rows = np.vstack([_strength_rows(mi, a, n), np.hstack([Gp, np.zeros((Gp.shape[0], 1))])])
        status, xs = lp.solve(c, rows, np.concatenate([p, hp]), A_eq, b, lo, hi)
    unbalanced: tuple = ()
    if gap_vector is not None:
        ag = np.abs(np.asarray(gap_vector, float))
        order = by_size(ag)                      # (ties in equation order)
        keep = order[ag[order] > GAP_TOL]
        unbalanced = tuple((problem.eq_name(j), v) for j, v in zip(keep.tolist(), ag[keep].tolist()))
    if status == 0:
        s = float(xs[n])
        x = xs[:n]
        at = x[mi] >= p + s * a - AT_LIMIT_TOL * np.maximum(a, 1.0) * max(s, 1.0)
        names, flat, gid, sizes = _group_arrays(groups)
        cnt = np.bincount(gid, weights=at[flat].astype(float), minlength=len(names)) if flat.size else np.zeros(0)
        hit = np.flatnonzero(cnt > 0)
        at_limit = {names[g]: (c, z) for g, c, z in zip(hit.tolist(), cnt[hit].astype(int).tolist(),
                                                         sizes[hit].tolist())}
        return Diagnosis(s, unbalanced, at_limit)
    # no strength suffices (HiGHS said so: c, A_eq are set): find the constraint that cannot be met
    limiting = "the equilibrium cannot be met within the bounds of the joint and contact forces"
    if polys:
        st2, _ = DiagnosisLP().solve(c, _strength_rows(mi, a, n), p, A_eq, b, lo, hi)
        if st2 == 0:
            limiting = "the GH force cannot point into the glenoid (stability cone)"
    return Diagnosis(math.inf, unbalanced, {}, limiting)


def summarise_diagnoses(notes) -> list[str]:
    """Grouped lines for the summary of many infeasible frames' diagnoses (not frame by frame)."""
    diags = [d for d in notes if d is not None]
    if not diags:
        return []
    s = np.array([d.strength_factor for d in diags])
    fin = s[np.isfinite(s)]
    lines = [f"why {len(diags)} frames are infeasible:"]
    if fin.size:
        lines.append(f"  strength they lack: median {np.median(fin):.2f}x, largest {fin.max():.2f}x the muscles' "
                     f"strength ({fin.size} frames)")
    if (~np.isfinite(s)).any():
        why = Counter(d.limiting for d in diags if not math.isfinite(d.strength_factor))
        for k, v in why.most_common(2):
            lines.append(f"  no strength suffices in {v} frames: {k}")
    eq = Counter(d.unbalanced[0][0] for d in diags if d.unbalanced)
    if eq:
        lines.append("  equation left most unbalanced: " + ", ".join(f"{k} ({v} frames)" for k, v in eq.most_common(3)))
    grp = Counter(g for d in diags for g, (k, n) in d.at_limit.items() if k >= max(1, n // 2))
    if grp:
        lines.append("  groups with half or more of their elements at their limit: "
                     + ", ".join(f"{k} ({v} frames)" for k, v in grp.most_common(5)))
    lines.append("  what to do: --reserves (penalised reserve actuators), a stronger parameter set "
                 "(--model das4_shoulder_osim), or a model scaled to the subject (musclefit scale)")
    return lines
