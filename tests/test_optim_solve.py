"""Front door: infeasible frames and their gap, reserve actuators, fallback, and that a
failed solve never carries forces."""
import numpy as np
import pytest

from musclefit.optim import Problem, Solver, solve
from musclefit.optim._testproblems import one_joint, shoulder_like

R, S = np.array([0.02, 0.04]), np.array([100.0, 200.0])


def _with(p, **kw):
    return Problem(**{**p.__dict__, **kw})


@pytest.mark.parametrize("backend", ["clarabel", "osqp", "ipopt", "daqp", "osqp_direct"])
def test_infeasible_moment_reports_least_squares_gap(backend):
    # the strongest the muscles can do is 0.02*100 + 0.04*200 = 10 N m; ask for 12
    p = one_joint(R, S, 12.0)
    sol = solve(p, "activation2", backend, fallback=None)
    assert sol.status == "infeasible", sol.extras.get("raw_status")
    assert sol.x is None and sol.activations is None and np.isnan(sol.objective)
    np.testing.assert_allclose(sol.gap, 2.0, rtol=1e-6)              # 12 - 10 N m
    assert sol.extras["gap_equation"] == "eq0"
    np.testing.assert_allclose(sol.extras["gap_x"], [100.0, 200.0], rtol=1e-6)


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_infeasible_reaction_bound_names_equation(backend):
    # a contact force that would have to pull (-7 N) cannot: gap 7 N on that row
    p = one_joint(R, S, 1.0, reaction=True, contact=True)
    b = p.b_eq.copy()
    b[3] = -7.0
    p = _with(p, b_eq=b, eq_names=("moment", "Fx", "Fy", "contact_row"))
    sol = solve(p, "activation2", backend, fallback=None)
    assert sol.status == "infeasible"
    np.testing.assert_allclose(sol.gap, 7.0, rtol=1e-6)
    assert sol.extras["gap_equation"] == "contact_row"


@pytest.mark.parametrize("backend", ["clarabel", "ipopt", "daqp", "osqp_direct"])
def test_reserves_closed_form(backend):
    """min sum a^2 + q z^2 s.t. r.F + z = M, F <= ub. With M = 12 N m both muscles sit
    at their maxima iff the multiplier 2 q z exceeds 2 ub_i / (r_i s_i^2); then
    z = M - r.ub = 2 N m exactly (q = 1)."""
    p = one_joint(R, S, 12.0)
    sol = solve(p, "activation2", backend, fallback=None, reserves=True)
    assert sol.status == "optimal_with_reserves", sol.fallback_note
    np.testing.assert_allclose(sol.x, [100.0, 200.0], rtol=1e-6)
    np.testing.assert_allclose(sol.reserves, [2.0], rtol=1e-6)
    np.testing.assert_allclose(sol.objective, 2.0 + 1.0 * 2.0 ** 2, rtol=1e-6)
    assert sol.eq_residual < 1e-6
    assert sol.gap == pytest.approx(2.0, rel=1e-6)


def test_reserves_interior_closed_form():
    """Reserves with no bound active: KKT 2 F_i / s_i^2 = lambda r_i, 2 q z = lambda:
    z = M / (1 + 2 q sum r_i^2 s_i^2 / 2) ... solved directly below."""
    # make it infeasible only through a second equation so the reserve problem is
    # interior in the muscles: row 2 says 0 = 1 (no variable), reserve takes it
    p = Problem(A_eq=[[0.02, 0.04], [0.0, 0.0]], b_eq=[1.0, 1.0], lb=[0, 0],
                ub=[100, 200], muscle_idx=[0, 1], scale=S, passive=[0, 0],
                reserve_weight=4.0)
    sol = solve(p, "activation2", "clarabel", fallback=None, reserves=True)
    assert sol.status == "optimal_with_reserves"
    # min a^2 + 4 (z1^2 + z2^2): z2 = 1 exactly; z1 from the first row
    q = 4.0
    lam = 1.0 / (np.sum(R ** 2 * S ** 2) / 2 + 1 / (2 * q))
    np.testing.assert_allclose(sol.reserves, [lam / (2 * q), 1.0], rtol=1e-6)
    np.testing.assert_allclose(sol.x, lam * R * S ** 2 / 2, rtol=1e-6)


def test_reserve_directions_matrix():
    # one reserve along a given direction of the 3 rows
    p = one_joint(R, S, 12.0, reaction=True)
    d = np.array([[1.0], [0.0], [0.0]])
    sol = solve(_with(p, reserves=d), "activation2", "clarabel", fallback=None, reserves=True)
    assert sol.status == "optimal_with_reserves" and sol.reserves.shape == (1,)
    np.testing.assert_allclose(sol.reserves, [2.0], rtol=1e-6)


def test_shoulder_size_infeasible_and_reserves():
    p = shoulder_like(0)
    heavy = _with(p, b_eq=p.b_eq * 50.0)        # 50x the loads: muscles cannot
    s1 = solve(heavy, "activation2", "clarabel", fallback=None)
    assert s1.status == "infeasible" and s1.gap > 1.0
    s2 = solve(heavy, "activation2", "clarabel", reserves=True)
    assert s2.status == "optimal_with_reserves"
    assert s2.reserves.shape == (18,) and s2.eq_residual < 1e-6 * (1 + np.abs(heavy.b_eq).max())
    assert s2.cone_violation < 1e-6 * (1 + np.abs(s2.x).max())
    # reserves only where needed: on the feasible frame the reserve path is not taken
    s3 = solve(p, "activation2", "clarabel", reserves=True)
    assert s3.status == "optimal" and s3.reserves is None


def test_fallback_once_and_said():
    p = shoulder_like(0)
    # IPOPT limited to 2 iterations cannot finish: falls back to Clarabel and says so
    sol = solve(p, "activation2", "ipopt", options={"ipopt.max_iter": 2})
    assert sol.status == "optimal" and sol.backend == "clarabel"
    assert "ipopt failed" in sol.fallback_note and "Maximum_Iterations_Exceeded" in sol.fallback_note
    ref = solve(p, "activation2", "clarabel", fallback=None)
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-6)


def test_no_fallback_means_failed_without_forces():
    sol = solve(shoulder_like(0), "activation2", "ipopt", fallback=None,
                options={"ipopt.max_iter": 2})
    assert sol.status == "failed" and sol.x is None and sol.activations is None
    assert "no fallback configured" in sol.fallback_note


def test_rank_deficient_reactions_fall_back_from_fast_path():
    # two identical reaction columns: the reactions are not determined, DAQP's
    # elimination cannot work; Clarabel solves it (muscles are still unique)
    p = one_joint(R, S, 1.0, reaction=True)
    A = np.hstack([p.A_eq, p.A_eq[:, [2]]])
    q = Problem(A, p.b_eq, np.append(p.lb, -np.inf), np.append(p.ub, np.inf), p.muscle_idx,
                p.scale, p.passive)
    sol = solve(q, "activation2", "daqp")
    assert sol.status == "optimal" and sol.backend == "clarabel"
    assert "rank-deficient" in sol.fallback_note
    np.testing.assert_allclose(sol.x[:2], solve(p, "activation2", "daqp").x[:2], rtol=1e-6)


def test_claimed_optimum_is_verified(monkeypatch):
    """A backend that returns a wrong point as 'optimal' is caught by the residual check."""
    from musclefit.optim.backends import daqp_
    orig = daqp_.DaqpCompiled.solve

    def lying(self, std, warm=None):
        r = orig(self, std, warm)
        r.x = r.x + 1.0
        return r
    monkeypatch.setattr(daqp_.DaqpCompiled, "solve", lying)
    p = one_joint(R, S, 1.0, reaction=True, contact=True)
    s = Solver(p, "activation2", "daqp", fallback=None).solve(p)
    assert s.status == "failed" and "claimed optimal, but equality residual" in s.fallback_note
    s = Solver(p, "activation2", "daqp", fallback="clarabel").solve(p)
    assert s.status == "optimal" and s.backend == "clarabel"


def test_solution_fields():
    p = one_joint(R, S, 1.0)
    s = solve(p)
    assert s.status == "optimal" and s.ok and s.criterion == "activation2"
    assert s.iterations >= 1 and s.solve_time > 0 and s.build_time >= 0
    for f in ("eq_residual", "bound_violation", "cone_violation", "ineq_violation"):
        assert getattr(s, f) <= 1e-8
    with pytest.raises(Exception):
        s.status = "failed"       # frozen


def test_minmax_reserves_on_fast_path_use_a_backend_that_can():
    # daqp does not take minmax with reserves; the reserve solve goes to Clarabel
    p = one_joint(R, S, 12.0)
    sol = solve(p, "minmax", "daqp", reserves=True)
    assert sol.status == "optimal_with_reserves" and sol.backend == "clarabel"
    np.testing.assert_allclose(sol.x, [100.0, 200.0], rtol=1e-6)
    np.testing.assert_allclose(sol.reserves, [2.0], rtol=1e-6)


def test_highs_status_table_names_exist():
    import highspy
    from musclefit.optim.backends.daqp_ import HIGHS_STATUS
    names = set(highspy.HighsModelStatus.__members__)
    assert set(HIGHS_STATUS) <= names and "kOptimal" in names


def test_claimed_infeasibility_is_verified(monkeypatch):
    """A backend that calls a feasible frame infeasible is contradicted by the gap."""
    from musclefit.optim.backends import RawResult, daqp_

    def liar(self, std, warm=None):
        return RawResult("infeasible", None, 0, 0.0, "made up")
    monkeypatch.setattr(daqp_.DaqpCompiled, "solve", liar)
    p = one_joint(R, S, 1.0, reaction=True, contact=True)
    s = Solver(p, "activation2", "daqp", fallback="clarabel").solve(p)
    assert s.status == "optimal" and s.backend == "clarabel"
    assert "claimed infeasible, but least-squares gap" in s.fallback_note


def test_gap_without_clarabel_uses_bounded_least_squares(monkeypatch):
    """Without Clarabel the gap still comes from the certified bounded least squares (with
    a fixed variable, lb == ub, which stays at its value)."""
    import importlib
    front = importlib.import_module("musclefit.optim.solve")   # the module, not solve()
    p = one_joint((0.02, 0.04, 0.03), (100.0, 200.0, 50.0), 12.0, ub=(100.0, 200.0, 0.0))
    s = Solver(p, "activation2", "daqp", fallback=None)
    monkeypatch.setattr(front, "installed", lambda: ["daqp"])
    g, x, method = s.gap(p)
    assert "BVLS" in method and "certified" in method
    np.testing.assert_allclose(x, [100.0, 200.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(g, [-2.0], atol=1e-9)
