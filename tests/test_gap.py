"""The least-squares equilibrium gap (musclefit.optim.gap): small problems with known
answers first, then the real model's infeasible frames against Clarabel's SOCP."""
from __future__ import annotations

import numpy as np
import pytest

from musclefit.optim import Problem
from musclefit.optim.gap import BY_BOUNDS_ONLY, BY_BVLS, BY_FACE, GapSolver, bvls, certify, gap_clarabel


def _random_box(seed, m=6, n=15):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, n))
    b = rng.normal(size=m) * 10.0
    lb = rng.uniform(-1.0, 0.0, n)
    ub = lb + rng.uniform(0.0, 2.0, n)
    lb[rng.random(n) < 0.15] = -np.inf
    ub[rng.random(n) < 0.15] = np.inf
    fx = rng.random(n) < 0.1
    ub[fx] = lb[fx] = np.where(np.isfinite(lb[fx]), lb[fx], 0.3)
    return A, b, lb, ub


def _problem(A, b, lb, ub, cones=(), muscles=None):
    n = A.shape[1]
    k = np.arange(n) if muscles is None else np.asarray(muscles)
    return Problem(A_eq=A, b_eq=b, lb=lb, ub=ub, muscle_idx=k, scale=np.ones(k.size), passive=np.zeros(k.size),
                   cones=tuple(cones))


@pytest.mark.parametrize("seed", range(12))
def test_bvls_finds_scipys_bounded_least_squares(seed):
    """The residual of scipy's own BVLS (the variables with lb == ub moved across), and a
    point the certificate accepts."""
    from scipy.optimize import lsq_linear

    A, b, lb, ub = _random_box(seed)
    x, r, on, solves, ok = bvls(A, b, lb, ub)
    assert ok
    fx = lb == ub
    ref = lsq_linear(A[:, ~fx], b - A[:, fx] @ lb[fx], bounds=(lb[~fx], ub[~fx]), method="bvls", tol=1e-14)
    rref = A[:, ~fx] @ ref.x + A[:, fx] @ lb[fx] - b
    assert np.linalg.norm(r) == pytest.approx(np.linalg.norm(rref), rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(r, rref, atol=1e-7 * (1 + np.abs(b).max()))
    assert np.all(x >= lb) and np.all(x <= ub) and np.all(x[fx] == lb[fx])
    np.testing.assert_allclose(certify(_problem(A, b, lb, ub), x), r, atol=1e-12)


def test_a_warm_start_gives_the_same_residual():
    A, b, lb, ub = _random_box(3)
    _, r0, on, _, _ = bvls(A, b, lb, ub)
    b2 = b + 0.05                                       # the next, slightly different frame
    x_cold, r_cold, _, s_cold, _ = bvls(A, b2, lb, ub)
    x_warm, r_warm, _, s_warm, ok = bvls(A, b2, lb, ub, start=on)
    assert ok
    np.testing.assert_allclose(r_warm, r_cold, atol=1e-10)
    assert s_warm <= s_cold


def test_certify_rejects_a_point_that_is_not_optimal_or_not_feasible():
    A, b, lb, ub = _random_box(5)
    p = _problem(A, b, lb, ub)
    x, r, on, _, _ = bvls(A, b, lb, ub)
    assert certify(p, x) is not None
    j = int(np.flatnonzero((on != 0) & np.isfinite(ub - lb) & (lb < ub))[0])
    y = x.copy()
    y[j] = 0.5 * (lb[j] + ub[j])                        # off its bound: no longer the optimum
    assert certify(p, y) is None
    y = x.copy()
    y[j] = ub[j] + 1.0                                   # out of its bounds
    assert certify(p, y) is None


def _face_problem():
    """Variables [a, R0, R1, R2, t]: a muscle a in [0, 1] asked for 5 (eq2: gap 4), a
    reaction R in the cone |(R1, R2)| <= R0 with R0 = 1 (eq0), and R1 + 0.1 t = 2 (eq1).
    The least-norm point of the bounds-only problem has R1 = 2 / 1.01, outside the cone;
    R1 = 0, t = 20 is on the same optimal face and inside it."""
    A = np.array([[0.0, 1.0, 0.0, 0.0, 0.0],
                  [0.0, 0.0, 1.0, 0.0, 0.1],
                  [1.0, 0.0, 0.0, 0.0, 0.0]])
    b = np.array([1.0, 2.0, 5.0])
    lb = np.array([0.0, -np.inf, -np.inf, -np.inf, -np.inf])
    ub = np.array([1.0, np.inf, np.inf, np.inf, np.inf])
    C = np.zeros((3, 5))
    C[0, 1] = C[1, 2] = C[2, 3] = 1.0
    return _problem(A, b, lb, ub, cones=(C,), muscles=[0])


def test_a_point_outside_the_cone_is_moved_within_its_face():
    p = _face_problem()
    x, r, *_ = bvls(p.A_eq, p.b_eq, p.lb, p.ub)
    v = p.cones[0] @ x
    assert np.hypot(v[1], v[2]) > v[0]                  # the least-squares point breaks the cone
    g, xg, method = GapSolver()(p)
    assert method == BY_FACE
    np.testing.assert_allclose(g, [0.0, 0.0, -4.0], atol=1e-12)
    v = p.cones[0] @ xg
    assert np.hypot(v[1], v[2]) <= v[0] * np.cos(np.pi / 32) + 1e-12
    np.testing.assert_allclose(p.A_eq @ xg - p.b_eq, g, atol=1e-12)


def _cone_active_problem():
    """R0 = 1 and R1 = 2 with |R1| <= R0: the nearest balanced point on the cone is
    R0 = R1 = 1.5, gap vector (0.5, -0.5)."""
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    b = np.array([1.0, 2.0])
    lb = np.array([-np.inf, -np.inf, -np.inf])
    ub = -lb
    return _problem(A, b, lb, ub, cones=(np.eye(3),), muscles=[2])


def test_a_cone_active_at_the_optimum_goes_to_clarabel():
    p = _cone_active_problem()
    gs = GapSolver()
    g, x, method = gs(p)
    assert "clarabel" in method and gs.counts["clarabel"] == 1
    np.testing.assert_allclose(g, [0.5, -0.5], atol=1e-6)


def test_without_clarabel_the_bounds_only_gap_says_so():
    g, x, method = GapSolver()(_cone_active_problem(), clarabel_ok=False)
    assert method == BY_BOUNDS_ONLY
    np.testing.assert_allclose(g, [0.0, 0.0], atol=1e-12)


def test_real_infeasible_frames_match_clarabels_socp():
    """FLX21 with seed 001's muscles (too weak for 2 kg): on every infeasible frame the
    certified gap has Clarabel's residual norm (never more than it, at most 1e-6 less:
    the interior point stops short) and its equation of the largest residual."""
    import musclefit
    from musclefit.kinematics import frames_from_motion
    from musclefit.motion import read_motion
    from musclefit.optim import solve
    from musclefit.statics import assemble, problem_of

    from conftest import REPO

    model = musclefit.load_model("das4_shoulder_barrientos2005")
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX21.csv")[40:200:4]
    asm = assemble(model, frames_from_motion(model, mo)[0])
    gs = GapSolver()
    n_inf = 0
    for j in range(asm.A.shape[0]):
        p = problem_of(asm, j, model.pcsa * 1e-4)
        if solve(p, "activation2", "daqp", fallback=None).status != "infeasible":
            continue
        n_inf += 1
        g, x, method = gs(p)
        assert method in (BY_BVLS, BY_FACE), method
        gc, xc, _ = gap_clarabel(p)
        nr, nc = np.linalg.norm(g), np.linalg.norm(gc)
        assert nr <= nc * (1 + 1e-9) and nr >= nc * (1 - 1e-6)
        assert np.argmax(np.abs(g)) == np.argmax(np.abs(gc))
        np.testing.assert_allclose(g, gc, atol=1e-3 * np.abs(gc).max())
        assert certify(p, x) is not None
    assert n_inf >= 5, n_inf


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(1, 8), n=st.integers(1, 14), dup=st.booleans(),
       zero=st.booleans())
def test_bvls_on_rank_deficient_boxes_matches_scipy(seed, m, n, dup, zero):
    """Duplicated and zero columns (the least-squares point is not unique, the free columns
    rank-deficient): the same residual norm as scipy's BVLS, and a point the certificate
    accepts (or, where it cannot, no claim that it does)."""
    from scipy.optimize import lsq_linear

    A, b, lb, ub = _random_box(seed, m, n)
    if dup and n > 1:
        A[:, -1] = A[:, 0]
    if zero:
        A[:, n // 2] = 0.0
    x, r, on, solves, ok = bvls(A, b, lb, ub)
    fx = lb == ub
    if (~fx).any():
        ref = lsq_linear(A[:, ~fx], b - A[:, fx] @ lb[fx], bounds=(lb[~fx], ub[~fx]), method="bvls", tol=1e-14)
        rref = A[:, ~fx] @ ref.x + A[:, fx] @ lb[fx] - b
    else:
        rref = A @ lb - b
    assert np.all(x >= lb) and np.all(x <= ub)
    np.testing.assert_allclose(r, A @ x - b, atol=1e-12 * (1 + np.abs(b).max()))
    # never worse than scipy's; never better than the optimum by more than rounding
    assert np.linalg.norm(r) <= np.linalg.norm(rref) * (1 + 1e-9) + 1e-9
    assert np.linalg.norm(r) >= np.linalg.norm(rref) * (1 - 1e-6) - 1e-9
    if ok:
        assert certify(_problem(A, b, lb, ub), x) is not None


def test_an_active_set_that_did_not_settle_is_not_taken(monkeypatch):
    """If BVLS stops before its optimum (its iteration limit), its point fails the
    certificate and is not reported: Clarabel answers, or without it scipy's BVLS over the
    bounds (and the method says which)."""
    import musclefit.optim.gap as gap

    p = _face_problem()
    true, *_ = GapSolver()(p)

    def stuck(A, b, lb, ub, start=None, max_iter=None):
        x = np.clip(np.zeros(A.shape[1]), lb, ub)          # a feasible point, far from optimal
        return x, A @ x - b, np.zeros(A.shape[1], np.int8), 1, False

    monkeypatch.setattr(gap, "bvls", stuck)
    g, x, method = gap.GapSolver()(p)
    assert "clarabel" in method
    # (Clarabel's interior point leaves 6e-4 on eq0 here: the norm and the equation agree)
    assert np.linalg.norm(g) == pytest.approx(np.linalg.norm(true), rel=1e-6)
    assert np.argmax(np.abs(g)) == np.argmax(np.abs(true)) == 2
    g, x, method = gap.GapSolver()(p, clarabel_ok=False)
    assert method == BY_BOUNDS_ONLY
    np.testing.assert_allclose(np.linalg.norm(g), 4.0, rtol=1e-6)   # eq2 alone: the cone is not met


def test_equations_by_size_name_ties_in_equation_order():
    """A moment left unbalanced at a joint is the same on both bones to rounding: such ties
    are listed in equation order, whatever the rounding, so that a note does not change
    with it; distinct sizes keep their order."""
    from musclefit.optim.gap import by_size

    g = np.array([0.5, -2.0, 2.0 * (1 + 1e-13), 1.0, 0.0, -1.0 * (1 - 1e-12)])
    assert by_size(g).tolist() == [1, 2, 3, 5, 0, 4]
    rng = np.random.default_rng(3)
    for _ in range(20):   # rounding-level noise never reorders, a real difference always does
        noisy = g * (1 + 1e-14 * rng.normal(size=g.size))
        assert by_size(noisy).tolist() == [1, 2, 3, 5, 0, 4]
    assert by_size(np.array([1.0, 1.0 + 1e-6])).tolist() == [1, 0]
    assert by_size(np.zeros(0)).tolist() == []


def test_after_a_move_into_the_cone_the_next_frame_starts_from_the_moved_point():
    """The pattern kept for the next frame is the moved point's, not the least squares'
    (on the shoulder the next frame's least squares then mostly lands in the cone by itself:
    benchmarks/bench_gap.py). Here the move pushes v to its upper bound, where the least
    squares had it free; the next answer is certified with the same residual."""
    # [a, R0, R1, R2, u, v]: a in [0, 1] asked for 5; R0 = 1; R1 + 0.1 u + 0.1 v = 2 puts R1
    # at 1.96, outside the cone |(R1, R2)| <= R0; moving R1 into it needs u + v up by ~10,
    # and v <= 1 stops v on the way
    A = np.array([[0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                  [0.0, 0.0, 1.0, 0.0, 0.1, 0.1],
                  [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    b = np.array([1.0, 2.0, 5.0])
    lb = np.array([0.0, -np.inf, -np.inf, -np.inf, -np.inf, -np.inf])
    ub = np.array([1.0, np.inf, np.inf, np.inf, np.inf, 1.0])
    C = np.zeros((3, 6))
    C[0, 1] = C[1, 2] = C[2, 3] = 1.0
    p = _problem(A, b, lb, ub, cones=(C,), muscles=[0])
    x0, _, on0, _, _ = bvls(A, b, lb, ub)
    assert on0[5] == 0                                   # the least squares has v free
    gs = GapSolver()
    g, x, method = gs(p)
    assert method == BY_FACE and x[5] == pytest.approx(1.0)
    assert gs.start.tolist() == [1, 0, 0, 0, 0, 1]       # v now starts at its upper bound
    g2, x2, method2 = gs(p)
    np.testing.assert_allclose(g2, g, atol=1e-12)
    assert certify(p, x2) is not None
