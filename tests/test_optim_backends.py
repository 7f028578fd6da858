"""Backends against a tight Clarabel reference on random shoulder-size problems, the
registry, warm starts and the compile-once cache."""
import numpy as np
import pytest

from musclefit.errors import BackendError
from musclefit.optim import Problem, Solver, backends, cone_to_polygon, criteria, solve
from musclefit.optim._testproblems import shoulder_like
from musclefit.optim.backends import REGISTRY, BackendInfo

# x tolerance [N] per criterion. 1e-3 N where the optimum is well conditioned. The
# cubed criterion is flat (curvature ~6 a / scale^2 ~ 2e-6 per N^2): Clarabel's 1e-9
# gap leaves ~1e-2 N (its agreement with IPOPT, measured 1e-3..1.2e-2 N). minmax's
# stage 2 sits in a thin set: 5e-3 N (measured up to 7.8e-4 N).
XTOL = {"activation2": 1e-3, "stress2": 1e-3, "force2": 1e-3, "activation3": 2e-2,
        "minmax": 5e-3}
OTOL = {"activation2": 1e-6, "stress2": 1e-6, "force2": 1e-6, "activation3": 1e-6,
        "minmax": 1e-5}


def polygonal(p, n_facets=32):
    G, h = cone_to_polygon(p.cones[0], n_facets)
    return Problem(p.A_eq, p.b_eq, p.lb, p.ub, p.muscle_idx, p.scale, p.passive, p.pcsa,
                   names=p.names, eq_names=p.eq_names, G=G, h=h)


def _agree(sol, ref, crit):
    assert sol.status == "optimal", (sol.backend, crit, sol.extras.get("raw_status"))
    assert abs(sol.objective - ref.objective) <= OTOL[crit] * abs(ref.objective)
    # |x - x_ref| <= XTOL + 1e-5 |x_ref|: the relative part covers the reference's own
    # accuracy on the large reactions (Clarabel at 1e-10 gap: ~4e-6 relative, e.g.
    # 2.5e-3 N on a 625 N reaction, seed 3 stress2, where DAQP's active-set answer and
    # IPOPT agree with each other better than with Clarabel)
    np.testing.assert_allclose(sol.x, ref.x, atol=XTOL[crit], rtol=1e-5)
    assert sol.eq_residual <= 1e-6 * (1 + np.max(np.abs(ref.x)))


def _claims(crit, cone):
    out = []
    for b in backends():
        if b["installed"] and crit in b["criteria"] and b["name"] != "clarabel":
            if cone == "exact" and b["cone"] == "polygon":
                continue
            out.append(b["name"])
    return out


@pytest.mark.parametrize("crit", sorted(criteria))
def test_shoulder_size_exact_cone_agrees_with_clarabel(crit):
    p = shoulder_like(0)
    assert (p.n, p.m) == (110, 18)
    ref = solve(p, crit, "clarabel", fallback=None)
    assert ref.status == "optimal" and ref.cone_violation <= 1e-6
    # the cone is active at this seed's optimum for some criteria, not vacuous
    for name in _claims(crit, "exact"):
        _agree(solve(p, crit, name, fallback=None), ref, crit)


@pytest.mark.parametrize("crit", ["activation2", "stress2", "force2", "minmax"])
def test_shoulder_size_polygon_agrees_with_clarabel(crit):
    pp = polygonal(shoulder_like(1))
    ref = solve(pp, crit, "clarabel", fallback=None)
    assert ref.status == "optimal", ref.extras["raw_status"]
    for name in _claims(crit, "polygon"):
        _agree(solve(pp, crit, name, fallback=None), ref, crit)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3, 4, 5])
@pytest.mark.parametrize("crit", ["activation2", "stress2", "force2", "minmax"])
def test_shoulder_size_more_seeds(seed, crit):
    pp = polygonal(shoulder_like(seed))
    ref = solve(pp, crit, "clarabel", fallback=None)
    assert ref.status == "optimal", ref.extras["raw_status"]
    for name in _claims(crit, "polygon"):
        sol = solve(pp, crit, name, fallback="clarabel")
        # a backend may fail (OSQP's polishing can, see osqp_direct_) but must then
        # say so and fall back; either way the answer must be right
        if sol.fallback_note:
            assert sol.backend == "clarabel" and name in sol.fallback_note
        _agree(sol, ref, crit)


def _gh_cone_active(p, sol):
    v = p.cones[0] @ sol.x
    return abs(np.hypot(v[1], v[2]) - v[0]) < 1e-6 * (1 + abs(v[0]))


def test_polygon_brackets_exact_cone_and_converges():
    """Inscribed polygon: smaller set, J >= J_exact; circumscribed: J <= J_exact; the
    gap shrinks with facets (bound: radius error 1 - cos(pi/N))."""
    # find a seed whose activation2 optimum has the GH cone active (not vacuous)
    for seed in range(40):
        p = shoulder_like(seed, load=3.0)
        ex = solve(p, "activation2", "clarabel", fallback=None)
        if ex.ok and _gh_cone_active(p, ex):
            break
    else:
        pytest.fail("no seed with an active GH cone")
    gaps = []
    for N in (8, 16, 32, 64):
        Gi, hi = cone_to_polygon(p.cones[0], N, inscribed=True)
        Gc, hc = cone_to_polygon(p.cones[0], N, inscribed=False)
        mk = lambda G, h: Problem(p.A_eq, p.b_eq, p.lb, p.ub, p.muscle_idx, p.scale,
                                  p.passive, G=G, h=h)
        ji = solve(mk(Gi, hi), "activation2", "daqp", fallback=None)
        jc = solve(mk(Gc, hc), "activation2", "daqp", fallback=None)
        assert ji.ok and jc.ok
        assert jc.objective <= ex.objective * (1 + 1e-9) <= ji.objective * (1 + 2e-9)
        # the inscribed answer satisfies the exact cone
        v = p.cones[0] @ ji.x
        assert np.hypot(v[1], v[2]) <= v[0] * (1 + 1e-9)
        gaps.append(ji.objective - jc.objective)
    assert all(a > b for a, b in zip(gaps, gaps[1:]))
    assert gaps[-1] < 0.05 * gaps[0]


def test_polygon_backend_given_exact_cone_uses_inscribed_polygon():
    p = shoulder_like(0)
    s = solve(p, "activation2", "daqp", fallback=None)
    v = p.cones[0] @ s.x
    assert s.ok and np.hypot(v[1], v[2]) <= v[0] * (1 + 1e-9)
    ref = solve(polygonal(p, 32), "activation2", "clarabel", fallback=None)
    np.testing.assert_allclose(s.x, ref.x, atol=1e-3)


def test_auto_backend_choice():
    p = shoulder_like(0)
    assert solve(p).backend == "clarabel"                    # exact cone: exact backend
    assert solve(polygonal(p)).backend == "daqp"             # QP without cones: fast path
    assert solve(p, "activation3").backend == "clarabel"         # exact cone: exact backend
    assert solve(polygonal(p), "activation3").backend == "daqp"  # no cone: the SQP on DAQP


def test_backends_listing():
    rows = {b["name"]: b for b in backends()}
    assert set(rows) == {"clarabel", "osqp", "ipopt", "daqp", "osqp_direct"}
    for b in rows.values():
        assert set(b) == {"name", "installed", "criteria", "cone", "extra"}
        assert "pip install" in b["extra"]
    assert rows["clarabel"]["cone"] == "exact" and "activation3" in rows["clarabel"]["criteria"]
    assert "minmax" not in rows["osqp"]["criteria"]


def test_unknown_backend_lists_installed():
    with pytest.raises(BackendError, match=r"unknown backend 'gurobi'; installed backends: "
                                           r"\['clarabel', 'osqp', 'ipopt', 'daqp'"):
        solve(shoulder_like(0), backend="gurobi")


def test_uninstalled_backend_says_what_to_install(monkeypatch):
    fake = BackendInfo("mosek", "mosek_", ("surely_not_installed_pkg",),
                           frozenset({"activation2"}), "exact", "pip install mosek")
    monkeypatch.setitem(REGISTRY, "mosek", fake)
    with pytest.raises(BackendError, match=r"backend 'mosek' is not installed \(missing "
                                           r"\['surely_not_installed_pkg'\]\); pip install mosek"):
        solve(shoulder_like(0), backend="mosek")
    assert not [b for b in backends() if b["name"] == "mosek"][0]["installed"]


def test_status_tables_are_explicit():
    from musclefit.optim.backends import _cvxpy_common, daqp_, ipopt_, osqp_direct_
    for mod in (_cvxpy_common, daqp_, ipopt_, osqp_direct_):
        assert set(mod.STATUS.values()) <= {"optimal", "infeasible", "failed"}
    import osqp
    assert set(osqp_direct_.STATUS) == set(osqp.SolverStatus)


def _drift(p, n, seed=7):
    rng = np.random.default_rng(seed)
    A, b = p.A_eq.copy(), p.b_eq.copy()
    for _ in range(n):
        A = A * (1 + 0.003 * rng.standard_normal(A.shape))
        b = b * (1 + 0.003 * rng.standard_normal(b.shape))
        yield Problem(A, b, p.lb, p.ub, p.muscle_idx, p.scale, p.passive, p.pcsa, names=p.names,
                      G=p.G, h=p.h)


@pytest.mark.parametrize("backend", ["daqp", "osqp_direct", "ipopt"])
def test_warm_start_same_answer_fewer_iterations(backend):
    base = polygonal(shoulder_like(2))
    s = Solver(base, "activation2", backend, fallback=None)
    prev, it_cold, it_warm = None, [], []
    for p in _drift(base, 6):
        cold = s.solve(p)
        warm = s.solve(p, warm=prev) if prev is not None else cold
        assert cold.ok and warm.ok
        np.testing.assert_allclose(warm.x, cold.x, atol=1e-3)
        if prev is not None:
            it_cold.append(cold.iterations)
            it_warm.append(warm.iterations)
        prev = warm
    assert np.mean(it_warm) < np.mean(it_cold)


def test_cache_compiles_once_per_structure():
    base = polygonal(shoulder_like(3))
    sols = [solve(p, "activation2", "clarabel") for p in _drift(base, 3, seed=11)]
    assert sols[0].build_time > 0
    assert all(s.build_time == 0 for s in sols[1:])
    assert all(s.ok for s in sols)


def test_solver_rejects_other_structure():
    from musclefit.errors import ProblemError
    s = Solver(shoulder_like(0), "activation2", "clarabel")
    with pytest.raises(ProblemError, match="structure differs"):
        s.solve(shoulder_like(0, cone=False))


def test_fast_path_frame_loop_is_fast_and_compiles_once():
    """A loose guard (50x the measured ~0.25 ms) against recompiling per frame."""
    import time
    from musclefit.optim import make_solver
    base = polygonal(shoulder_like(4))
    probs = list(_drift(base, 60, seed=5))
    s = make_solver(base, "activation2", "daqp", fallback=None)
    impl = s._primary.impl
    prev, times = None, []
    for p in probs:
        t0 = time.perf_counter()
        prev = s.solve(p, warm=prev, check=False)
        times.append(time.perf_counter() - t0)
        assert prev.ok and prev.build_time == 0
    assert s._primary.impl is impl
    assert np.median(times) < 0.0125
