"""Per-frame measurements in this process: our solvers, the reference, the two baselines.

Every run goes over *runs* of consecutive frames (lists of frame indices of one trial): the
solver is compiled once, each frame is warm-started from the previous frame of the same run,
the first frame of a run starts cold. Durations are ``time.perf_counter`` differences.
"""
from __future__ import annotations

import time
import warnings
from collections import Counter

import numpy as np

from _bench_common import frame_checks

#: The Clarabel reference: gap and feasibility tolerances 1e-12 (the clarabel backend's own
#: are 1e-10). Measured on ABD01: the backend's own settings differ from these by < 2e-6 N,
#: 1e-11 by < 3e-7 N. activation3 keeps the backend's cubic settings: at 1e-11 or 1e-12
#: Clarabel ends "inaccurate" on most frames of the cubic criterion.
REFERENCE_OPTIONS = dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, tol_ktratio=1e-10, max_iter=500)


def run_frames(asm, runs, pcsa, criterion, backend, options=None, fallback="auto", keep_x=True):
    """Solve the frames of ``runs`` with one :class:`musclefit.optim.Solver`.

    Returns a dict: ``records`` (frame -> status, objective, x, checks, backend),
    ``problem_s`` and ``solve_s`` (per-frame durations of ``problem_of`` and
    ``Solver.solve``), ``backend_s`` (the backend's own time inside the solve, as the
    Solution reports it in ``extras["backend_time"]``: without the front door's checks), ``build_s`` (``make_solver``), ``backends_used``, ``fallback_frames``
    (frames answered by another backend than the one asked for), ``notes`` (first few
    fallback notes).
    """
    from musclefit import statics
    from musclefit.optim import make_solver

    records, tp, ts, tb = {}, [], [], []
    used = Counter()
    notes = []
    solver = None
    build = 0.0
    fb = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for run in runs:
            prev = None
            for i in run:
                t0 = time.perf_counter()
                p = statics.problem_of(asm, i, pcsa)
                t1 = time.perf_counter()
                if solver is None:
                    kw = {} if options is None else dict(options=options)
                    solver = make_solver(p, criterion, backend, fallback=fallback, **kw)
                    t1b = time.perf_counter()
                    build = t1b - t1
                    t1 = t1b
                s = solver.solve(p, warm=prev)
                t2 = time.perf_counter()
                tp.append(t1 - t0)
                ts.append(t2 - t1)
                tb.append(s.extras.get("backend_time") if s.extras else None)
                used[s.backend] += 1
                if s.backend != solver.backend_name:
                    fb += 1
                    if len(notes) < 3 and s.fallback_note:
                        notes.append(s.fallback_note[:200])
                ok = s.x is not None
                records[i] = dict(status=s.status, objective=s.objective, backend=s.backend,
                                  x=s.x.copy() if ok and keep_x else (s.x if ok else None),
                                  checks=frame_checks(asm, i, s.x) if ok else None)
                prev = s if ok else None
    return dict(records=records, problem_s=tp, solve_s=ts, backend_s=tb, build_s=build, backends_used=dict(used),
                fallback_frames=fb, notes=notes,
                backend_resolved=getattr(solver, "backend_name", backend))


# --------------------------------------------------------------------------- baselines
def cvxpy_rebuild(asm, runs, pcsa, tol=1e-10):
    """Baseline: a new cvxpy problem built, canonicalised and solved (Clarabel) every frame.

    The same problem as musclefit's ``activation2`` with the exact GH cone::

        min sum ((x_m - passive) / scale)^2  s.t.  A x = b, lb <= x <= ub,
            ||(C g)_{1:}|| <= (C g)_0,

    with Clarabel at the clarabel backend's tolerances (1e-10), warm start not possible
    (the problem is new each frame). This is how most cvxpy scripts are written.
    """
    import cvxpy as cp

    records, ts = {}, []
    lay = asm.layout
    k = lay.n_muscles
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for run in runs:
            for i in run:
                t0 = time.perf_counter()
                x = cp.Variable(lay.n)
                lb, ub = asm.lb[i], asm.ub[i]
                il, iu = np.flatnonzero(np.isfinite(lb)), np.flatnonzero(np.isfinite(ub))
                C = asm.cone[i]
                g = x[lay.gh]
                cons = [asm.A[i] @ x == asm.b[i], x[il] >= lb[il], x[iu] <= ub[iu],
                        cp.SOC(C[0] @ g, C[1:] @ g)]
                a = cp.multiply(1.0 / asm.scale[i], x[:k] - asm.passive[i])
                prob = cp.Problem(cp.Minimize(cp.sum_squares(a)), cons)
                try:
                    prob.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
                    ok = prob.status == cp.OPTIMAL and x.value is not None
                except cp.error.SolverError:
                    ok = False
                ts.append(time.perf_counter() - t0)
                xv = np.asarray(x.value, float) if ok else None
                obj = float(np.sum(((xv[:k] - asm.passive[i]) / asm.scale[i]) ** 2)) if ok else float("nan")
                records[i] = dict(status="optimal" if ok else "failed", objective=obj, x=xv,
                                  checks=frame_checks(asm, i, xv) if ok else None, backend="cvxpy-rebuild")
    return dict(records=records, solve_s=ts)


def slsqp(asm, runs, pcsa, ftol=1e-10, maxiter=500):
    """Baseline: ``scipy.optimize.minimize(method="SLSQP")`` on the same ``activation2`` problem.

    Equalities ``A x = b`` and the GH cone ``(C g)_0 - ||(C g)_{1:}|| >= 0`` as SLSQP
    constraints with analytic Jacobians, bounds as bounds, analytic gradient of the
    objective, warm start from the previous frame's answer (cold: the middle of the
    bounds for muscles, 0 for reactions). ``ftol`` 1e-10, ``maxiter`` 500. A frame counts as
    solved when SLSQP reports success; its residuals are reported as they are.
    """
    from scipy.optimize import minimize

    records, ts, iters = {}, [], []
    lay = asm.layout
    k = lay.n_muscles
    gh = np.arange(lay.gh.start, lay.gh.stop)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for run in runs:
            x0 = None
            for i in run:
                t0 = time.perf_counter()
                A, b, lb, ub = asm.A[i], asm.b[i], asm.lb[i], asm.ub[i]
                sc, pa, C = asm.scale[i], asm.passive[i], asm.cone[i]

                def f(x):
                    a = (x[:k] - pa) / sc
                    return float(a @ a)

                def df(x):
                    g = np.zeros_like(x)
                    g[:k] = 2.0 * (x[:k] - pa) / sc ** 2
                    return g

                def cone(x):
                    v = C @ x[gh]
                    return np.array([v[0] - np.sqrt(v[1] ** 2 + v[2] ** 2 + 1e-12)])

                def dcone(x):
                    v = C @ x[gh]
                    r = np.sqrt(v[1] ** 2 + v[2] ** 2 + 1e-12)
                    J = np.zeros((1, x.size))
                    J[0, gh] = C[0] - (v[1] * C[1] + v[2] * C[2]) / r
                    return J

                if x0 is None:
                    x0 = np.zeros(lay.n)
                    x0[:k] = 0.5 * (lb[:k] + ub[:k])
                bounds = [(None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
                          for lo, hi in zip(lb, ub)]
                r = minimize(f, x0, jac=df, method="SLSQP", bounds=bounds,
                             constraints=[dict(type="eq", fun=lambda x: A @ x - b, jac=lambda x: A),
                                          dict(type="ineq", fun=cone, jac=dcone)],
                             options=dict(ftol=ftol, maxiter=maxiter))
                ts.append(time.perf_counter() - t0)
                iters.append(int(r.nit))
                ok = bool(r.success)
                xv = np.asarray(r.x, float) if ok else None
                records[i] = dict(status="optimal" if ok else "failed", objective=f(r.x) if ok else float("nan"),
                                  x=xv, checks=frame_checks(asm, i, xv) if ok else None, backend="scipy-slsqp",
                                  message=str(r.message))
                x0 = np.asarray(r.x, float) if ok else None
    return dict(records=records, solve_s=ts, iterations=iters)


def batch_fast_path(asm, pcsa, criterion):
    """The batched fast path ``solve_motion`` takes with daqp.

    :func:`musclefit.optim.solve_many` on a whole assembled trial
    (``ProblemBatch.from_assembled``, GH cone as DAQP's polygon) with ``backend="daqp"``
    and no fallback. Returns the same fields as :func:`run_frames`: ``solve_s`` per frame
    = the frame's DAQP update + solve plus the batched set-up divided by the frames (so
    the median is a per-frame cost of the whole solve step), ``backend_s`` = the DAQP
    update + solve alone. Frames the batched path hands back (``solve_many`` then solves
    them per frame) count as failed here. Returns None when this version of musclefit has
    no batched path or the criterion is of another kind than QP, the cube (an SQP on DAQP)
    and min-max (HiGHS, then DAQP).
    """
    try:
        from musclefit.optim import ProblemBatch, get_criterion, solve_many
    except ImportError:
        return None
    if get_criterion(criterion).kind not in ("QP", "SOCP/power-cone", "LP+QP"):
        return None
    n = asm.A.shape[0]
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sols = list(solve_many(ProblemBatch.from_assembled(asm, pcsa), criterion, "daqp", fallback=None))
    wall = time.perf_counter() - t0
    setup_total = float(sols[0].extras.get("batch_setup_time", 0.0)) if sols else 0.0
    setup = setup_total / max(n, 1)
    records, st, bs, notes = {}, [], [], []
    n_ok = 0
    for i, s in enumerate(sols):
        ok = bool(s.extras.get("batched"))
        n_ok += ok
        x = np.asarray(s.x, float) if ok else None
        records[i] = dict(status="optimal" if ok else "handed back", objective=float(s.objective) if ok else float("nan"),
                          backend="daqp", x=x, checks=frame_checks(asm, i, x) if ok else None)
        own = float(s.extras.get("backend_time", 0.0)) if ok else 0.0
        st.append(own + setup)
        bs.append(own)
        if not ok and len(notes) < 3:
            notes.append(str(s.extras.get("batch_note", "")))
    return dict(records=records, problem_s=[0.0] * n, solve_s=st, backend_s=bs,
                build_s=setup_total, backends_used={"daqp (batched)": int(n_ok)},
                fallback_frames=int(n - n_ok), notes=notes,
                backend_resolved="daqp (batched)", wall_s=wall)
