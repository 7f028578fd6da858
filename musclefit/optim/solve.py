"""Front door: :func:`solve` and the per-structure :class:`Solver`.

A :class:`Solver` is compiled from one problem's *structure*
(:meth:`Problem.structure_key`) and solves any frame of that structure with
``solver.solve(problem, warm=previous_solution)``. :func:`solve` keeps a small cache of
solvers keyed by structure, criterion, backend and options, so calling it frame after
frame compiles once.

What the front door does around a backend, for every solve:

1. ``problem.check()`` (unless ``check=False``), criterion -> standard form;
2. the backend's answer is *verified* on the full problem: equality residual
   ``max |A x - b|``, bound, inequality and cone violations must be below
   ``tol * (1 + scale)`` (``tol = 1e-6``); a claimed optimum that fails this is a failure;
3. a claimed infeasibility is confirmed by the least-squares equilibrium gap
   ``min ||A x - b||_2 over lb <= x <= ub, G x <= h, cones`` (:mod:`musclefit.optim.gap`:
   a bounded least squares, certified optimal for the exact problem, or else the SOCP in
   Clarabel; over the bounds alone if Clarabel is missing). If the gap is below the
   equality tolerance, the claim was wrong: a failure;
4. a failure falls back once to a second backend (``fallback``) and says so;
5. a confirmed infeasible frame is reported as ``"infeasible"`` with the gap and the
   equation where it is largest, or, with ``reserves=True``, re-solved with reserve
   actuators (``A x + R z = b``, penalty ``reserve_weight ||z||^2``) as
   ``"optimal_with_reserves"``.

A failed or infeasible solve never carries ``x``: it is ``None``.
"""
from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np

from musclefit.errors import BackendError, ProblemError
from musclefit.optim.backends import (REGISTRY, RawResult, check_backend, choose_backend, choose_fallback,
                                      get_backend, installed)
from musclefit.optim.criteria import LP_QP, get_criterion, objective_value, standard_form
from musclefit.optim.gap import by_size
from musclefit.optim.problem import Problem, ProblemBatch
from musclefit.optim.verify import TOL, verify

__all__ = ["Solution", "Solver", "make_solver", "solve", "solve_many", "TOL"]
_STATUSES = ("optimal", "optimal_with_reserves", "infeasible", "failed")


def frozen_record(cls, values: dict):
    """The instance of the frozen dataclass ``cls`` whose fields are ``values`` (every field,
    no more): what ``cls(**values)`` makes, without its ``__init__``'s ``object.__setattr__``
    of each field in turn (5 us a call, two calls a frame of a motion: its ``Solution`` and
    its ``FrameResult``). For classes without ``__post_init__``."""
    obj = object.__new__(cls)
    object.__setattr__(obj, "__dict__", values)
    return obj


@dataclass(frozen=True, eq=False)
class Solution:
    """Result of one frame.

    Attributes
    ----------
    status : {"optimal", "optimal_with_reserves", "infeasible", "failed"}
    x : (n,) array or None
        Variables (None unless status starts with "optimal").
    objective : float
        Criterion value at ``x`` (minmax: stage-2 value ``sum w a^2``; its ``t*`` is in
        ``extras["t_star"]``); with reserves it includes the reserve penalty. NaN if no x.
    activations : (k,) array or None
        ``(x[muscle_idx] - passive) / scale``.
    eq_residual, bound_violation, cone_violation, ineq_violation : float
        ``max |A_eq x - b_eq|`` (with reserves: of ``A x + R z - b``), ``max(lb - x,
        x - ub, 0)``, ``max(||u|| - w, 0)`` over cones, ``max(G x - h, 0)``.
    backend : str
        Backend that produced the answer.
    fallback_note : str
        Empty, or what failed and which backend took over.
    build_time, solve_time : float
        Seconds to compile the solver(s) used by this call (0 if cached) and to solve.
    iterations : int
    reserves : (r,) array or None
        Reserve actuator values (only with ``optimal_with_reserves``).
    gap : float or None
        For infeasible frames: the largest equation gap ``max |A x_ls - b|`` of the
        least-squares point (see module docstring); ``extras["gap_equation"]`` names the
        equation.
    extras : dict
        Backend-specific (warm-start data, ``t_star``, raw status, gap details).
    """

    status: str
    x: np.ndarray | None
    objective: float
    activations: np.ndarray | None
    eq_residual: float
    bound_violation: float
    cone_violation: float
    ineq_violation: float
    backend: str
    criterion: str
    fallback_note: str = ""
    build_time: float = 0.0
    solve_time: float = 0.0
    iterations: int = 0
    reserves: np.ndarray | None = None
    gap: float | None = None
    extras: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True if the solve produced forces (possibly with reserves)."""
        return self.status.startswith("optimal")


class _Compiled:
    """A backend compiled for one standard-form structure (with timing)."""

    def __init__(self, name, std, crit_name, options):
        info, mod = get_backend(name, crit_name)
        t0 = time.perf_counter()
        try:
            self.impl = mod.build(std, crit_name, options)
        except ValueError as exc:   # structure the backend cannot take
            raise BackendError(f"backend {name!r} cannot take this problem: {exc}") from exc
        self.build_time = time.perf_counter() - t0
        self.name, self.info = name, info


class Solver:
    """Static-optimisation solver compiled once for one problem structure.

    Parameters
    ----------
    problem : Problem
        Any frame of the structure (its numbers are not kept).
    criterion : str or Criterion
        One of :data:`musclefit.optim.criteria.criteria`.
    backend : str
        A registered backend name, or ``"auto"``:
        ``choose_backend(criterion, exact_cones=bool(problem.cones))`` (DAQP for the
        QP/min-max kinds without exact cones; Clarabel otherwise; see
        :func:`musclefit.optim.choose_backend`).
    fallback : str, None or "auto"
        Backend to try once if the first fails (``"auto"``: Clarabel, or IPOPT if the
        first was Clarabel; :func:`~musclefit.optim.backends.choose_fallback`). ``None``
        disables.
    reserves : bool
        Re-solve confirmed infeasible frames with reserve actuators.
    options : dict, optional
        Backend options (e.g. ``n_facets`` for polygon backends, solver tolerances).

    A Solver owns solver workspaces that each ``solve`` overwrites: use one per thread.
    The solve carries no warm-start state of its own; pass the previous Solution as
    ``warm``. Its gap (:meth:`gap`) keeps the last gap's bound pattern to start the next;
    that changes only how fast it is found (the gap vector is unique).
    """

    def __init__(self, problem: Problem, criterion: str = "activation2", backend: str = "auto",
                 fallback: str | None = "auto", reserves: bool = False, options: dict | None = None):
        self.crit = get_criterion(criterion)
        criterion = self.crit.name
        self.key = problem.structure_key()
        self.backend_name = (choose_backend(self.crit, exact_cones=bool(problem.cones))
                             if backend == "auto" else backend)
        self.fallback_name = (choose_fallback(self.backend_name, self.crit)
                              if fallback == "auto" else fallback)
        if self.fallback_name is not None and self.fallback_name != "auto":
            check_backend(self.fallback_name, criterion)   # fail early on a bad name (no import)
        self.reserves = reserves
        self.options = dict(options or {})
        std = standard_form(problem, self.crit)
        self._primary = _Compiled(self.backend_name, std, criterion, self.options)
        self._fallback = None
        self._reserve = None
        self._gap = None

    # -- lazily compiled helpers -------------------------------------------------
    def _get_fallback(self, std):
        if self._fallback is None:
            self._fallback = _Compiled(self.fallback_name, std, self.crit.name,
                                       self.options if self.fallback_name == self.backend_name else None)
        return self._fallback

    def _get_reserve(self, std_r):
        if self._reserve is None:
            name = self.backend_name
            if self.crit.kind == LP_QP and not REGISTRY[name].reserves_minmax:
                name = self.fallback_name or "clarabel"
            try:
                self._reserve = _Compiled(name, std_r, self.crit.name, self.options
                                          if name == self.backend_name else None)
            except BackendError:
                self._reserve = _Compiled(self.fallback_name or "clarabel", std_r, self.crit.name, None)
        return self._reserve

    def gap(self, problem: Problem):
        """Least-squares equilibrium gap: ``min ||A x - b|| s.t. bounds, G, cones``.

        Returns ``(gap_vector, x_ls, method)``; see :mod:`musclefit.optim.gap` (a
        certified bounded least squares, warm-started from this Solver's last gap;
        Clarabel's SOCP where that cannot be certified).
        """
        if self._gap is None:
            from musclefit.optim.gap import GapSolver

            self._gap = GapSolver(int(self.options.get("n_facets", 32)))
        return self._gap(problem, clarabel_ok="clarabel" in installed())

    # -- the solve -------------------------------------------------------------
    def _run(self, comp, std, warm):
        try:
            raw = comp.impl.solve(std, warm)
        except Exception as exc:   # a solver crash is a failed solve, not a result
            raw = RawResult("failed", None, 0, float("nan"), f"exception: {exc!r}")
        if raw.status == "optimal" and raw.x is not None:
            v = verify(std.A, std.b, std.lb, std.ub, raw.x, G=std.G, h=std.h, cones=std.cones)
            bad = v.failures()
            if bad:
                raw.status = "failed"
                raw.raw_status += " (claimed optimal, but " + ", ".join(bad) + ")"
            else:
                raw.extras["_viol"] = (float(v.eq), float(v.bound), float(v.ineq), float(v.cone))
        elif raw.status == "optimal":
            raw.status = "failed"
        return raw

    def solve(self, problem: Problem, warm: Solution | None = None, check: bool = True,
              claim: RawResult | None = None) -> Solution:
        """Solve one frame of this solver's structure.

        Parameters
        ----------
        problem : Problem
            The frame's numbers; its structure must match the solver's.
        warm : Solution, optional
            The previous frame's solution (warm start where the backend can use it).
        check : bool
            Validate the problem first (60-100 us; skip only for trusted input).
        claim : RawResult, optional
            The primary backend's answer for this very frame, already computed (the
            batched path hands back a frame it found infeasible with its claim): taken
            instead of solving again, and confirmed, fallen back or re-solved with reserves
            as any answer of the primary backend.
        """
        if check:
            problem.check()
            if problem.structure_key() != self.key:
                raise ProblemError("problem structure differs from the one this Solver was built "
                                   "for (sizes, muscle_idx, finite-bound pattern, G rows, cones or "
                                   "reserves); build a new Solver or use musclefit.optim.solve")
        t0 = time.perf_counter()
        # (a claim needs no standard form unless it falls back: 70 us an infeasible frame)
        std = standard_form(problem, self.crit) if claim is None else None
        build = 0.0
        comp = self._primary
        raw = self._run(comp, std, warm) if claim is None else claim
        note = ""
        gapinfo = None
        if raw.status == "infeasible":
            gvec, xls, method = self.gap(problem)
            g = float(np.max(np.abs(gvec)))
            eqs = 1.0 + max(float(np.max(np.abs(problem.b_eq))),
                            float(np.max(np.abs(problem.A_eq) @ np.abs(xls))))
            if g <= TOL * eqs:
                raw.status = "failed"
                raw.raw_status += f" (claimed infeasible, but least-squares gap is {g:.3g})"
            else:
                j = int(by_size(gvec)[0])
                gapinfo = dict(gap=g, gap_vector=gvec, gap_equation=problem.eq_name(j),
                               gap_method=method, gap_x=xls)
        if raw.status == "failed" and self.fallback_name is not None:
            first = f"{comp.name} failed ({raw.raw_status})"
            if std is None:
                std = standard_form(problem, self.crit)
            fresh = self._fallback is None
            comp = self._get_fallback(std)
            if fresh:
                build += comp.build_time
            raw = self._run(comp, std, None)
            note = f"{first}; fell back to {comp.name}: {raw.status}"
            if raw.status == "infeasible" and gapinfo is None:
                gvec, xls, method = self.gap(problem)
                j = int(by_size(gvec)[0])
                gapinfo = dict(gap=float(np.max(np.abs(gvec))), gap_vector=gvec,
                               gap_equation=problem.eq_name(j), gap_method=method, gap_x=xls)
        elif raw.status == "failed":
            note = f"{comp.name} failed ({raw.raw_status}); no fallback configured"
        if raw.status == "infeasible" and self.reserves:
            std_r = standard_form(problem, self.crit, use_reserves=True)
            fresh = self._reserve is None
            rcomp = self._get_reserve(std_r)
            if fresh:
                build += rcomp.build_time
            rraw = self._run(rcomp, std_r, None)
            if rraw.status == "optimal":
                return self._make("optimal_with_reserves", rraw, std_r, problem, rcomp.name,
                                  note, build, t0, gapinfo)
            note = (note + "; " if note else "") + f"reserve solve by {rcomp.name}: {rraw.status}"
        return self._make(raw.status, raw, std, problem, comp.name, note, build, t0, gapinfo)

    def _make(self, status, raw, std, problem, name, note, build, t0, gapinfo):
        extras = dict(raw.extras)
        extras["raw_status"] = raw.raw_status
        extras["backend_time"] = raw.solve_time
        viol = extras.pop("_viol", (np.nan,) * 4)
        gap = None
        if gapinfo is not None:
            gap = gapinfo["gap"]
            extras.update(gapinfo)
        if (problem.cones if std is None else std.cones) and REGISTRY[name].cone == "polygon":
            nf = int(self.options.get("n_facets", 32)) if name == self.backend_name else 32
            extras["cone_approximation"] = (f"inscribed {nf}-gon: at most "
                                            f"{1 - np.cos(np.pi / nf):.2%} of the cone radius lost")
        if status.startswith("optimal"):
            y = raw.x
            x = y[: std.n]
            extras["y"] = y
            act = (x[problem.muscle_idx] - problem.passive) / problem.scale
            obj = objective_value(std, y)
            res = y[std.z_idx] if status == "optimal_with_reserves" else None
        else:
            x = act = res = None
            obj = float("nan")
        return Solution(status=status, x=x, objective=obj, activations=act, eq_residual=viol[0],
                        bound_violation=viol[1], cone_violation=viol[3], ineq_violation=viol[2], backend=name,
                        criterion=self.crit.name, fallback_note=note, build_time=build,
                        solve_time=time.perf_counter() - t0, iterations=raw.iterations, reserves=res, gap=gap,
                        extras=extras)


def make_solver(problem: Problem, criterion: str = "activation2", backend: str = "auto",
                **kw) -> Solver:
    """Build a :class:`Solver` for the structure of ``problem`` (see :class:`Solver`)."""
    return Solver(problem, criterion, backend, **kw)


_CACHE: "OrderedDict[tuple, Solver]" = OrderedDict()
_CACHE_SIZE = 32


def solve(problem: Problem, criterion: str = "activation2", backend: str = "auto",
          warm: Solution | None = None, fallback: str | None = "auto", reserves: bool = False,
          options: dict | None = None, check: bool = True) -> Solution:
    """Solve one frame's static optimisation.

    .. math:: \\min_x J(x) \\ \\text{s.t.}\\ A_{eq} x = b_{eq},\\ lb \\le x \\le ub,\\
              G x \\le h,\\ \\|(C_j x)_{1:}\\| \\le (C_j x)_0

    Compiles (once per structure, criterion, backend and options; cached) a
    :class:`Solver` and solves. ``build_time`` in the Solution is nonzero only on the
    call that compiled. See :class:`Solver` for the parameters and the module docstring
    for what is verified.
    """
    if check:
        problem.check()
    solver, built = _cached_solver(problem, get_criterion(criterion), backend, fallback, reserves, options)
    sol = solver.solve(problem, warm, check=False)
    if built:
        sol = replace(sol, build_time=sol.build_time + built)
    return sol


def _cached_solver(problem, crit, backend, fallback, reserves, options):
    """(Solver, its build time if it was compiled now, else 0) from the structure cache."""
    key = (problem.structure_key(), crit, backend, fallback, reserves,
           tuple(sorted((options or {}).items())))
    solver = _CACHE.get(key)
    if solver is not None:
        _CACHE.move_to_end(key)
        return solver, 0.0
    solver = Solver(problem, crit, backend, fallback, reserves, options)
    _CACHE[key] = solver
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return solver, solver._primary.build_time


# --------------------------------------------------------------------------- many frames
@dataclass(frozen=True, eq=False)
class _Batched:
    """A backend's batched answer after the front door's vectorised verification."""

    good: np.ndarray        # (N,) bool: optimal and verified
    note: np.ndarray        # (N,) object: why a frame was handed back ("" if good)
    raw: object             # the backend's RawBatch
    verification: object    # Verification over all frames
    objective: np.ndarray   # (N,)
    activations: np.ndarray # (N, k)
    setup_time: float


def _solve_batched(mod, name, batch: ProblemBatch, crit, options, warm):
    """Call the backend's ``solve_many`` and verify its answers; None if it declines."""
    t0 = time.perf_counter()
    raw = mod.solve_many(batch, crit, options, warm)
    if raw is None:
        return None
    t1 = time.perf_counter()
    x = raw.x
    claimed = np.asarray(raw.status == "optimal", dtype=bool)
    v = verify(batch.A, batch.b, batch.lb, batch.ub, x, cones=batch.cone, cone_idx=batch.cone_idx)
    good = claimed & v.ok
    note = np.full(len(batch), "", dtype=object)
    for j in np.flatnonzero(~good):
        note[j] = (f"{name} answer failed the verification ({', '.join(v.failures(j))})" if claimed[j]
                   else str(raw.raw_status[j]) or str(raw.status[j]))
    idx = batch.muscle_idx
    xm = x[:, idx]
    with np.errstate(invalid="ignore"):
        obj = crit.objective(xm, batch.scale, batch.passive, batch.pcsa, batch.weight_vector())
        act = (xm - batch.passive) / batch.scale
    # set-up: everything of the backend's call that is not a frame's own solve, and the check
    setup = (t1 - t0) - float(np.sum(raw.solve_time)) + (time.perf_counter() - t1)
    return _Batched(good, note, raw, v, obj, act, setup)


def solve_many(batch: ProblemBatch, criterion="activation2", backend: str = "auto", *,
               reserves: bool = False, fallback: str | None = "auto", options: dict | None = None,
               warm: Solution | None = None, check: bool = True):
    """Solve the N frames of a :class:`ProblemBatch`; an iterator of one Solution per frame.

    The multi-frame front door, for every backend. ``backend="auto"`` is
    :func:`~musclefit.optim.choose_backend` ``(criterion)`` (the motion rule: DAQP for the
    QP, min-max and cubed kinds, cones as inscribed polygons).

    1. If the backend module has ``solve_many`` (see :mod:`musclefit.optim.backends`), it
       sets the chunk up once and solves frame after frame, warm-started; every answer is
       verified by :func:`~musclefit.optim.verify` (vectorised, the tolerance of the
       per-frame path). Its Solutions have ``extras["batched"] = True``; the first frame's
       ``build_time`` carries the batched set-up, each ``solve_time`` the frame's own
       update + solve.
    2. Every frame it hands back (not solved, failed the check, or all frames when the
       backend has no ``solve_many`` or declines), is solved through the per-frame
       :class:`Solver` (compiled once per structure, cached as :func:`solve` does),
       warm-started from the previous frame's Solution that has forces, with its
       infeasibility confirmation, fallback and reserves (a frame the backend found
       infeasible is not solved again: its claim goes straight to the confirmation). The
       reason it was handed back is
       in ``extras["batch_note"]`` and, when the per-frame solve has no note of its own, in
       ``fallback_note`` as ``"batched fast path: <reason>; solved per frame"`` (``confirmed
       per frame`` for an infeasibility claim).

    Parameters
    ----------
    batch : ProblemBatch
    criterion : str or Criterion
    backend : str
        A registered backend name or ``"auto"``.
    reserves, fallback, options :
        As :class:`Solver` (``options`` also go to the backend's ``solve_many``).
    warm : Solution, optional
        The solution before the first frame (e.g. the last of the previous chunk).
    check : bool
        Validate the batch (vectorised, :meth:`ProblemBatch.check`: every frame's numbers,
        and the structure they share), once; the frames solved per frame are not checked
        again.

    Returns
    -------
    iterator of Solution, in frame order. Argument errors (criterion, backend, shapes) are
    raised by this call, not by the first ``next``.
    """
    crit = get_criterion(criterion)
    if not isinstance(batch, ProblemBatch):
        raise ProblemError(f"solve_many takes a ProblemBatch, not {type(batch).__name__}; "
                           "use musclefit.optim.solve for one Problem")
    if check:
        batch.check()
    crit._need(batch.pcsa)
    name = choose_backend(crit) if backend == "auto" else backend
    _, mod = get_backend(name, crit.name)
    if fallback not in (None, "auto"):
        check_backend(fallback, crit.name)
    return _iter_many(batch, crit, name, mod, reserves, fallback, options, warm, check)


def _iter_many(batch, crit, name, mod, reserves, fallback, options, warm, check):
    bt = None
    if hasattr(mod, "solve_many") and len(batch):
        bt = _solve_batched(mod, name, batch, crit, options, warm)
    prev = warm
    solver = None
    for j in range(len(batch)):
        if bt is not None and bt.good[j]:
            v, raw = bt.verification, bt.raw
            x = raw.x[j]
            extras = dict(raw.extras[j]) if raw.extras is not None else {}
            extras.update(y=x, raw_status=str(raw.raw_status[j]), backend_time=float(raw.solve_time[j]),
                          batched=True)
            if j == 0:
                extras["batch_setup_time"] = bt.setup_time
            sol = frozen_record(Solution, dict(
                status="optimal", x=x, objective=float(bt.objective[j]), activations=bt.activations[j],
                eq_residual=float(v.eq[j]), bound_violation=float(v.bound[j]), cone_violation=float(v.cone[j]),
                ineq_violation=float(v.ineq[j]), backend=name, criterion=crit.name, fallback_note="",
                build_time=bt.setup_time if j == 0 else 0.0, solve_time=float(raw.solve_time[j]),
                iterations=int(raw.iterations[j]), reserves=None, gap=None, extras=extras))
        else:
            p = batch.problem(j)   # (checked with the batch: ProblemBatch.check covers each frame)
            if solver is None:
                solver, built = _cached_solver(p, crit, name, fallback, reserves, options)
            else:
                built = 0.0
            claim = None
            if bt is not None and bt.raw.status[j] == "infeasible":
                # the backend's own infeasibility claim for this frame: confirmed (gap),
                # fallen back or re-solved with reserves, not solved a second time
                claim = RawResult("infeasible", None, int(bt.raw.iterations[j]), float(bt.raw.solve_time[j]),
                                  str(bt.raw.raw_status[j]))
            sol = solver.solve(p, warm=prev, check=False, claim=claim)
            if bt is not None and j == 0:
                built += bt.setup_time
            if built:
                sol = replace(sol, build_time=sol.build_time + built)
            if bt is not None and bt.note[j]:
                how = "confirmed" if claim is not None else "solved"
                note = sol.fallback_note or f"batched fast path: {bt.note[j]}; {how} per frame"
                sol = replace(sol, fallback_note=note, extras={**sol.extras, "batch_note": str(bt.note[j])})
        if sol.x is not None:
            prev = sol
        yield sol
