"""Problem validation (one clear error per bad input) and the cone helpers."""
import math

import numpy as np
import pytest

from musclefit.errors import BackendError, ProblemError
from musclefit.optim import Problem, cone_to_polygon, gh_cone_matrix, solve
from musclefit.optim._testproblems import one_joint, shoulder_like


def _with(p, **kw):
    return Problem(**{**p.__dict__, **kw})


def test_valid_problem_passes_check():
    assert one_joint().check() is not None
    assert shoulder_like(0).check() is not None


def test_nan_in_A_names_row_equation_and_variable():
    p = shoulder_like(0)
    A = p.A_eq.copy()
    A[7, 3] = np.nan
    with pytest.raises(ProblemError, match=r"A_eq.*row 7 \(equation 'scapula_Fy'\).*'muscle3'"):
        _with(p, A_eq=A).check()


def test_nan_in_b_names_equation():
    p = shoulder_like(0)
    b = p.b_eq.copy()
    b[13] = np.inf
    with pytest.raises(ProblemError, match=r"b_eq.*element 13 \(equation 'humerus_Fy'\)"):
        _with(p, b_eq=b).check()


def test_lb_above_ub_names_variable():
    p = one_joint()
    with pytest.raises(ProblemError, match=r"variable 1 \('m1'\): lb = 5 > ub = 4"):
        _with(p, lb=np.array([0.0, 5.0]), ub=np.array([100.0, 4.0])).check()


def test_nan_bound_is_an_error_not_a_free_bound():
    p = one_joint()
    with pytest.raises(ProblemError, match=r"ub\[0\].*NaN.*-inf/\+inf"):
        _with(p, ub=np.array([np.nan, 200.0])).check()


@pytest.mark.parametrize("field,value,msg", [
    ("A_eq", np.zeros((2, 2)), r"A_eq has shape \(2, 2\); expected \(m, n\) = \(1, 2\)"),
    ("ub", np.zeros(3), r"ub has shape \(3,\); expected \(2,\)"),
    ("scale", np.ones(3), r"scale has shape \(3,\); expected \(2,\)"),
    ("passive", np.ones(1), r"passive has shape \(1,\)"),
    ("muscle_idx", np.array([0, 5]), r"muscle_idx has indices outside \[0, 2\)"),
    ("muscle_idx", np.array([1, 1]), r"muscle_idx repeats"),
    ("weights", np.ones(3), r"weights has shape \(3,\)"),
    ("names", ("a", "b", "c"), r"names has 3 entries; expected 2"),
    ("names", ("a", "a"), r"names repeats 'a'"),
    ("cones", (np.zeros((2, 2)),), r"cones\[0\] has shape \(2, 2\); expected \(3, 2\)"),
    ("G", np.zeros((1, 2)), r"G and Problem.h must be given together"),
])
def test_wrong_shapes(field, value, msg):
    with pytest.raises(ProblemError, match=msg):
        _with(one_joint(), **{field: value}).check()


def test_nonpositive_scale_names_muscle():
    with pytest.raises(ProblemError, match=r"scale\[1\] \(muscle 'm1'\) = 0"):
        _with(one_joint(), scale=np.array([100.0, 0.0])).check()


def test_negative_weight_names_muscle():
    with pytest.raises(ProblemError, match=r"weights\[0\] \(muscle 'm0'\)"):
        _with(one_joint(), weights=np.array([-1.0, 1.0])).check()


def test_unknown_weight_name():
    with pytest.raises(ProblemError, match=r"weights names 'deltoid', which is not a muscle"):
        one_joint(weights={"deltoid": 2.0}).check()


def test_solve_rejects_bad_input_before_any_backend():
    p = one_joint()
    A = p.A_eq.copy()
    A[0, 0] = np.nan
    with pytest.raises(ProblemError, match="A_eq"):
        solve(_with(p, A_eq=A))


def test_unknown_criterion():
    with pytest.raises(ProblemError, match=r"unknown criterion 'activation4'.*activation2"):
        solve(one_joint(), "activation4")


def test_stress2_without_pcsa():
    with pytest.raises(ProblemError, match="needs Problem.pcsa"):
        solve(one_joint(), "stress2", "clarabel")


def test_criterion_backend_cannot_take_names_both():
    with pytest.raises(BackendError, match=r"backend 'osqp' cannot take criterion 'activation3'"
                                           r".*backends that can: \['clarabel', 'ipopt', 'daqp'\]"):
        solve(one_joint(), "activation3", "osqp")


def test_sparse_A_accepted():
    import scipy.sparse as sp
    p = one_joint(reaction=True)
    ps = _with(p, A_eq=sp.csr_matrix(p.A_eq))
    np.testing.assert_allclose(solve(ps, backend="daqp").x, solve(p, backend="daqp").x)


# ---------------------------------------------------------------- cone helpers
def _circle_points(n=720):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([np.ones(n), np.cos(a), np.sin(a)])   # (w, u1, u2) on the cone


@pytest.mark.parametrize("N", [3, 8, 32])
def test_inscribed_polygon_is_inside_cone_and_bound_is_tight(N):
    C = np.eye(3)
    G, h = cone_to_polygon(C, N, inscribed=True)
    assert G.shape == (N, 3) and np.all(h == 0)
    rho = math.cos(math.pi / N)
    pts = _circle_points()
    # points on the circle of radius rho are admitted; the polygon vertices lie on the
    # unit circle (inscribed), and nothing outside the unit circle is admitted
    inner = pts.copy()
    inner[1:] *= rho
    assert np.all(G @ inner <= 1e-12)
    outer = pts.copy()
    outer[1:] *= 1 + 1e-9
    assert np.all(np.max(G @ outer, axis=0) > 0)
    verts = np.stack([np.ones(N), np.cos(2 * np.pi * (np.arange(N) + 0.5) / N),
                      np.sin(2 * np.pi * (np.arange(N) + 0.5) / N)])
    np.testing.assert_allclose(np.max(G @ verts, axis=0), 0.0, atol=1e-12)


@pytest.mark.parametrize("N", [4, 32])
def test_circumscribed_polygon_contains_cone(N):
    G, _ = cone_to_polygon(np.eye(3), N, inscribed=False)
    pts = _circle_points()
    assert np.all(G @ pts <= 1e-12)
    far = pts.copy()
    far[1:] /= math.cos(math.pi / N) * (1 - 1e-9)
    assert np.all(np.max(G @ far, axis=0) > 0)


def test_polygon_rows_imply_nonnegative_normal():
    G, _ = cone_to_polygon(np.eye(3), 3)
    assert np.all(G @ np.array([-1e-3, 0, 0]) > 0)   # w < 0 violates some facet


def test_polygon_bad_arguments():
    with pytest.raises(ProblemError, match="n_facets = 2"):
        cone_to_polygon(np.eye(3), 2)
    with pytest.raises(ProblemError, match=r"shape \(2, 3\)"):
        cone_to_polygon(np.eye(3)[:2], 8)


def test_gh_cone_boundary_at_published_limits():
    # a reaction tilted exactly theta_max superiorly (in the n-t1 plane) is on the cone
    th, ph = math.radians(44.37), math.radians(38.55)
    Rq, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    C = gh_cone_matrix(Rq.T, [2, 3, 4], 6, th, ph)
    for ang, lim in ((0.0, th), (math.pi / 2, ph)):
        local = np.array([1.0, math.tan(lim) * math.cos(ang), math.tan(lim) * math.sin(ang)])
        x = np.zeros(6)
        x[2:5] = Rq @ local * 300.0
        v = C @ x
        np.testing.assert_allclose(np.hypot(v[1], v[2]), v[0], rtol=1e-12)
        x[2:5] = Rq @ (local * [1, 1.01, 1.01]) * 300.0
        v = C @ x
        assert np.hypot(v[1], v[2]) > v[0]
