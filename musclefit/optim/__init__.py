"""Static optimisation: problem, criteria, backends, the front doors for one frame and many.

Model-independent: the shoulder model builds the numbers of a frame's problem, this
package solves it. Units are SI (N, N m, m^2).

Problem (see :mod:`musclefit.optim.problem`)::

    min_x  J(x)   s.t.  A_eq x = b_eq,  lb <= x <= ub,  G x <= h,
                        ||(C_j x)[1:]|| <= (C_j x)[0]       (e.g. the GH stability cone)

with muscle variables ``x[muscle_idx]``, activations ``a = (x - passive) / scale``.

Public API
----------
``Problem(A_eq, b_eq, lb, ub, muscle_idx, scale, passive, pcsa=None, weights=None,
names=None, eq_names=None, G=None, h=None, cones=(), reserves=None, reserve_weight=1.0)``
    Frozen dataclass; ``.check()`` raises :class:`~musclefit.errors.ProblemError` naming
    the field and element.
``cone_to_polygon(C, n_facets=32, inscribed=True) -> (G, h)``
    Polyhedral approximation of a cone (inscribed: conservative, <= 1 - cos(pi/N) of the
    radius lost). ``gh_cone_matrix(R_glenoid, gh_idx, n, theta_max, phi_max)`` builds C.
``ProblemBatch(*, A, b, lb, ub, muscle_idx, scale, passive, pcsa=None, weights=None,
cone=None, cone_idx=None, names=None, eq_names=None, reserves=None, reserve_weight=1.0)``
    N frames of one structure as stacked arrays ((N, m, n), (N, m), (N, n), (N, k), the
    cone rows (N, 3, q) on the variables ``cone_idx``); ``.problem(j) -> Problem``,
    ``.check()``, ``batch[a:b]``, ``ProblemBatch.from_assembled(asm, pcsa, gh_cone=True,
    weights=None)`` (frame j equals ``musclefit.statics.problem_of(asm, j, ...)``).
``criteria``, ``Criterion``, ``register_criterion(criterion, *, replace=False)``
    dict name -> :class:`Criterion` (``activation2`` default, ``stress2``, ``force2``,
    ``activation3``, ``minmax``). A criterion is data: ``J = sum (c x - d)^power`` with
    its ``coefficients(scale, passive, pcsa, weights) -> (c, d)`` (vectorised over
    frames), its ``kind`` (``QP``, ``LP+QP`` with ``stage1 -> (e, f)``,
    ``SOCP/power-cone``), ``stages`` and ``objective(...)``. Registering one is the whole
    of adding a criterion: every backend taking its kind, ``solve_many``'s batched path
    (QP kind) and the CLI choices follow.
``backends() -> list[dict]``, ``register_backend(info, module=None)``
    name, installed, criteria (derived from the kinds it declares), cone handling, extra
    (what to install) of each backend: ``clarabel``, ``osqp`` (cvxpy), ``ipopt``
    (CasADi), ``daqp`` (fast reduced QP path, batched for every kind, the cube
    by SQP; HiGHS for the LP stage of minmax), ``osqp_direct``. The protocol is in :mod:`musclefit.optim.backends`.
``choose_backend(criterion, *, exact_cones=False) -> str``
    What ``backend="auto"`` means, everywhere: daqp for every kind (the cubed criterion
    by SQP), clarabel without DAQP, ipopt if neither is installed;
    ``exact_cones=True`` (the per-frame front door, for a Problem with cones) skips the
    polygon backends.
``solve(problem, criterion="activation2", backend="auto", warm=None, fallback="auto",
reserves=False, options=None, check=True) -> Solution``
    Cached per structure: repeated frames compile once.
``solve_many(batch, criterion="activation2", backend="auto", *, reserves=False,
fallback="auto", options=None, warm=None, check=True) -> iterator of Solution``
    The multi-frame front door, for every backend: the backend's batched ``solve_many``
    where it has one (DAQP: set up once, warm-started frame loop), then every frame it
    hands back, and all frames of the other backends, through the per-frame
    :class:`Solver`, warm-started from the previous frame, with its infeasibility
    confirmation, fallback and reserves. A handed-back frame's reason is in
    ``extras["batch_note"]`` (and ``fallback_note``: ``"batched fast path: ...; solved
    per frame"``).
``Solver(problem, criterion, backend, fallback, reserves, options)`` / ``make_solver``
    Explicit per-structure solver: ``solver.solve(problem, warm=prev, check=True)``.
``verify(A, b, lb, ub, x, *, G=None, h=None, cones=None, cone_idx=None, tol=TOL)``
    The one answer check (vectorised over frames; ``TOL = 1e-6`` relative) that the
    Solver, ``solve_many`` and the benchmarks use; ``.ok``, ``.failures(i)``.
``Solution``
    Frozen dataclass: status (optimal, optimal_with_reserves, infeasible, failed), x,
    objective, activations, eq_residual, bound_violation, cone_violation,
    ineq_violation, backend, criterion, fallback_note, build_time, solve_time,
    iterations, reserves, gap, extras.

Speed (``python -m musclefit.optim._measure``; 110 variables, 18 equations, 2 shared
cores): the ``daqp`` fast path takes 0.27 ms cold / 0.21 ms warm per frame through
``Solver.solve(check=False)`` (bare DAQP 0.09 / 0.035 ms); Clarabel 4 ms, OSQP 14-18
ms, IPOPT 20 (warm) - 55 (cold) ms. ``check()`` adds ~0.06-0.1 ms. On the DAS4 shoulder
(114 variables, 103 muscles, 60-frame abduction with 2 kg, warm): 0.37 ms per feasible
frame. An infeasible frame costs more for its least-squares gap (:mod:`musclefit.optim.gap`:
a certified bounded least squares, 0.44 ms median on ABD01 with seed 001's parameters,
``benchmarks/bench_gap.py``; 4 ms where Clarabel's SOCP is needed).

Example
-------
>>> import numpy as np
>>> from musclefit.optim import Problem, solve
>>> # two muscles with moment arms 0.02 and 0.04 m balancing 1 N m, F0 = 100, 200 N
>>> p = Problem(A_eq=[[0.02, 0.04]], b_eq=[1.0], lb=[0, 0], ub=[100, 200],
...             muscle_idx=[0, 1], scale=[100, 200], passive=[0, 0])
>>> sol = solve(p)
>>> sol.status, np.round(sol.x, 3).tolist()
('optimal', [2.941, 23.529])
"""
from musclefit.optim.backends import BackendInfo, backends, choose_backend, register_backend
from musclefit.optim.criteria import (Criterion, criteria, get_criterion, register_criterion, standard_form,
                                      MINMAX_REL_SLACK, MINMAX_ABS_SLACK)
from musclefit.optim.problem import Problem, ProblemBatch, cone_to_polygon, gh_cone_matrix
from musclefit.optim.solve import Solution, Solver, make_solver, solve, solve_many
from musclefit.optim.verify import TOL, Verification, verify

__all__ = ["Problem", "ProblemBatch", "Solution", "Solver", "make_solver", "solve", "solve_many",
           "criteria", "Criterion", "get_criterion", "register_criterion", "standard_form",
           "backends", "BackendInfo", "register_backend", "choose_backend", "verify", "Verification",
           "TOL", "cone_to_polygon", "gh_cone_matrix", "MINMAX_REL_SLACK", "MINMAX_ABS_SLACK"]
