"""musclefit.spatial: the one rotation layer (numpy and CasADi), its sequences and gimbal rules."""
from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from musclefit import spatial as sp
from musclefit.spatial import (
    BRANCHES,
    SEQUENCES,
    SINGULAR_TOL,
    as_scipy,
    axis_angle,
    ca_axis_angle,
    ca_compose,
    ca_elementary,
    ca_rot_x,
    ca_rot_xyz,
    ca_rot_y,
    ca_rot_z,
    ca_skew,
    compose,
    decompose,
    elementary,
    rot_xyz,
    skew,
)

CASES = sorted(BRANCHES)  # (sequence, branch)
RNG = np.random.default_rng(20261214)
HSET = settings(max_examples=60, deadline=None)


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def _product(seq, a):
    """The explicit intrinsic product, one frame."""
    return elementary(seq[0], a[0]) @ elementary(seq[1], a[1]) @ elementary(seq[2], a[2])


# random rotations: (n, 4) quaternions, normalised (hypothesis shrinks towards simple ones,
# identity and half turns included, i.e. gimbal lock of every sequence)
quats = arrays(np.float64, st.tuples(st.integers(1, 12), st.just(4)),
               elements=st.floats(-1, 1, allow_nan=False, width=64)).filter(
    lambda q: np.all(np.linalg.norm(q, axis=1) > 0.1))


def _rotations(q):
    return Rotation.from_quat(q / np.linalg.norm(q, axis=1, keepdims=True)).as_matrix()


def _angles(seq, branch, n, margin=1e-3):
    lo, hi = BRANCHES[(seq, branch)]
    a = RNG.uniform(-np.pi, np.pi, (n, 3))
    a[:, 1] = RNG.uniform(lo + margin, hi - margin, n)
    return a


# --------------------------------------------------------------------------- elementary
def test_elementary_right_hand_rule_and_scipy():
    e = np.eye(3)
    assert np.allclose(elementary("Z", np.pi / 2) @ e[0], e[1])
    assert np.allclose(elementary("X", np.pi / 2) @ e[1], e[2])
    assert np.allclose(elementary("Y", np.pi / 2) @ e[2], e[0])
    t = RNG.uniform(-4, 4, 50)
    for k, ax in enumerate("XYZ"):
        r = elementary(ax, t)
        assert r.shape == (50, 3, 3)
        assert np.allclose(r, Rotation.from_euler(ax, t[:, None]).as_matrix(), atol=1e-15)
        assert np.allclose(r, axis_angle(np.eye(3)[k], t), atol=1e-15)
        assert np.array_equal(elementary(ax.lower(), t[3]), r[3])


# --------------------------------------------------------------------------- compose
@pytest.mark.parametrize("seq", SEQUENCES)
def test_compose_is_the_intrinsic_product_and_scipys(seq):
    a = RNG.uniform(-np.pi, np.pi, (200, 3))
    r = compose(seq, a)
    assert r.shape == (200, 3, 3)
    assert np.array_equal(r[7], compose(seq, a[7]))
    assert np.allclose(r, np.stack([_product(seq, x) for x in a]), atol=1e-15)
    assert np.allclose(r, Rotation.from_euler(seq, a).as_matrix(), atol=1e-14)  # upper case: intrinsic


def test_rot_xyz_is_opensim_body_fixed_xyz():
    a = RNG.uniform(-np.pi, np.pi, (100, 3))
    r = rot_xyz(a)
    assert r.shape == (100, 3, 3)
    assert np.allclose(r, np.stack([elementary("X", x) @ elementary("Y", y) @ elementary("Z", z) for x, y, z in a]),
                       atol=1e-15)
    assert np.allclose(r, Rotation.from_euler("XYZ", a).as_matrix(), atol=1e-14)
    # body-fixed X-Y-Z = space-fixed z-y-x
    assert np.allclose(r, Rotation.from_euler("zyx", a[:, ::-1]).as_matrix(), atol=1e-14)
    assert np.array_equal(rot_xyz(a[3]), r[3])
    assert np.array_equal(rot_xyz(list(a[3])), r[3])


def test_axis_angle_rodrigues():
    axis = np.array([0.3, -1.2, 0.5])  # not unit: normalised
    t = RNG.uniform(-4, 4, 40)
    r = axis_angle(axis, t)
    assert r.shape == (40, 3, 3)
    u = axis / np.linalg.norm(axis)
    assert np.allclose(r, Rotation.from_rotvec(t[:, None] * u).as_matrix(), atol=1e-15)
    assert axis_angle(axis, 0.7).shape == (3, 3)
    assert np.array_equal(axis_angle(axis, t[5]), r[5])
    assert np.allclose(r @ u, u)  # the axis is fixed


def test_skew_is_the_cross_product():
    a, b = RNG.normal(size=(2, 5, 4, 3))
    s = skew(a)
    assert s.shape == (5, 4, 3, 3)
    assert np.allclose(np.einsum("...ij,...j->...i", s, b), np.cross(a, b), atol=1e-15)
    assert np.array_equal(s, -np.swapaxes(s, -1, -2))


# --------------------------------------------------------------------------- decompose
@HSET
@given(quats)
def test_round_trip_any_rotation(q):
    """compose(decompose(R)) = R for every sequence, branch and middle-angle method."""
    r = _rotations(q)
    for seq, branch in CASES:
        lo, hi = BRANCHES[(seq, branch)]
        for middle in ("atan2", "entry"):
            a = decompose(seq, r, unwrap=False, branch=branch, middle=middle)
            assert a.shape == (len(r), 3)
            assert np.all((a[:, 1] >= lo - 1e-15) & (a[:, 1] <= hi + 1e-15)), (seq, branch)
            assert np.all(np.abs(a[:, [0, 2]]) <= np.pi), (seq, branch)
            # arcsin/arccos lose digits next to the lock; atan2 keeps the middle angle, but the
            # outer ones come from matrix entries of the size of the lock distance d (cos of the
            # middle angle for Tait-Bryan sequences, its sine for proper Euler ones), whose
            # rounding (2.2e-16 absolute) turns them by up to eps / d
            d = np.abs(np.sin(a[:, 1]) if seq[0] == seq[2] else np.cos(a[:, 1]))
            tol = np.maximum(1e-13, 2.2e-16 / np.maximum(d, 1e-300)) if middle == "atan2" else 1e-7
            assert np.all(np.abs(compose(seq, a) - r).max(axis=(1, 2)) < tol), (seq, branch, middle)


@HSET
@given(st.integers(0, 2 ** 32 - 1))
def test_round_trip_angles_away_from_gimbal_lock(seed):
    rng = np.random.default_rng(seed)
    for seq, branch in CASES:
        lo, hi = BRANCHES[(seq, branch)]
        a = rng.uniform(-np.pi, np.pi, (50, 3))
        a[:, 1] = rng.uniform(lo + 1e-3, hi - 1e-3, 50)
        b = decompose(seq, compose(seq, a), unwrap=False, branch=branch)
        assert np.max(np.abs(_wrap(b - a))) < 1e-10, (seq, branch)


@pytest.mark.parametrize("seq,branch", CASES)
def test_decompose_agrees_with_scipy(seq, branch):
    a = _angles(seq, branch, 500)
    r = compose(seq, a)
    b = decompose(seq, r, unwrap=False, branch=branch)
    s = Rotation.from_matrix(r).as_euler(seq)  # scipy: middle in [-pi/2, pi/2] or [0, pi]
    if seq == "YXY" and branch == "isb":  # (a, b, c) == (a + pi, -b, c + pi)
        s = np.stack([s[:, 0] + np.pi, -s[:, 1], s[:, 2] + np.pi], axis=1)
    assert np.max(np.abs(_wrap(b - s))) < 1e-10


def test_the_two_yxy_branches_are_the_same_rotations():
    r = compose("YXY", _angles("YXY", "isb", 300))
    isb = decompose("YXY", r, unwrap=False)
    pos = decompose("YXY", r, unwrap=False, branch="positive")
    assert np.all(isb[:, 1] <= 0) and np.all(pos[:, 1] >= 0)
    assert np.allclose(pos[:, 1], -isb[:, 1], atol=1e-15)
    assert np.allclose(_wrap(pos[:, [0, 2]] - isb[:, [0, 2]] - np.pi), 0, atol=1e-12)
    assert np.allclose(compose("YXY", pos), r, atol=1e-14)


def test_isb_humerus_meaning():
    # right arm abducted 90 deg in the coronal plane: plane 0, elevation -90 deg
    r = elementary("X", -np.pi / 2)
    assert np.allclose(r @ [0, -1, 0], [0, 0, 1])
    assert np.allclose(decompose("YXY", r), [0, -np.pi / 2, 0], atol=1e-15)
    # forward flexion: plane of elevation +90 deg; the positive branch says (-90, +90, 180)
    r = compose("YXY", [np.pi / 2, -np.pi / 2, 0.0])
    assert np.allclose(r @ [0, -1, 0], [1, 0, 0], atol=1e-15)
    assert np.allclose(_wrap(decompose("YXY", r, branch="positive") - [-np.pi / 2, np.pi / 2, np.pi]), 0,
                       atol=1e-15)


def test_decompose_takes_a_scipy_rotation_and_as_scipy_round_trips():
    r = compose("YXZ", _angles("YXZ", "isb", 10))
    assert np.array_equal(decompose("YXZ", Rotation.from_matrix(r)), decompose("YXZ", Rotation.from_matrix(r).as_matrix()))
    assert np.allclose(as_scipy(r).as_matrix(), r, atol=1e-15)
    assert np.allclose(as_scipy(r[0]).as_matrix(), r[0], atol=1e-15)


# --------------------------------------------------------------------------- gimbal lock
LOCKS = [("YXY", "isb", 0.0), ("YXY", "isb", -np.pi), ("YXY", "positive", 0.0), ("YXY", "positive", np.pi),
         ("YXZ", "isb", np.pi / 2), ("YXZ", "isb", -np.pi / 2), ("ZXY", "isb", np.pi / 2), ("ZXY", "isb", -np.pi / 2)]


@pytest.mark.parametrize("seq,branch,middle", LOCKS)
def test_gimbal_lock_keeps_the_previous_first_angle(seq, branch, middle):
    lock = np.array([[0.0, middle, 0.8], [0.5, middle, 0.3], [0.2, middle, -1.0]])
    r = compose(seq, lock)
    b = decompose(seq, r, branch=branch)
    assert np.allclose(compose(seq, b), r, atol=1e-13)
    assert np.allclose(b[:, 0], 0.0)  # first frame (and every later singular one): 0
    assert np.allclose(b[:, 1], middle)
    # a regular frame before the lock fixes the first angle for the whole singular run
    lo, hi = BRANCHES[(seq, branch)]
    pre = np.array([[0.7, 0.5 * (lo + hi), 0.1], [0.9, 0.5 * (lo + hi), 0.1]])
    r2 = compose(seq, np.vstack([pre, lock]))
    b2 = decompose(seq, r2, branch=branch)
    assert np.allclose(compose(seq, b2), r2, atol=1e-13)
    assert np.allclose(b2[2:, 0], 0.9, atol=1e-12)
    # a single matrix at the lock: first angle 0, the rest in the third
    one = decompose(seq, r[1], branch=branch)
    assert one[0] == 0.0 and np.allclose(compose(seq, one), r[1], atol=1e-14)


def test_gimbal_lock_differs_from_scipys_rule_only_in_the_split():
    r = compose("YXZ", [0.4, np.pi / 2, 0.3])  # only a - c... here a + c... is defined
    ours = decompose("YXZ", r)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns at gimbal lock and sets the third angle to 0
        theirs = Rotation.from_matrix(r).as_euler("YXZ")
    assert ours[0] == 0.0
    assert np.allclose(compose("YXZ", ours), compose("YXZ", theirs), atol=1e-12)


@pytest.mark.parametrize("eps", [1e-14, 1e-11, 1e-8, 1e-5])
def test_near_gimbal_lock(eps):
    a = np.array([[0.4, -eps, 0.9], [1.2, -eps, -0.5]])
    r = compose("YXY", a)
    b = decompose("YXY", r)
    tol = 1e-13 + (2 * eps if eps < SINGULAR_TOL else 0.0)
    assert np.max(np.abs(compose("YXY", b) - r)) <= tol
    assert np.allclose(b[:, 0] + b[:, 2], a[:, 0] + a[:, 2], atol=1e-6)


def test_unwrap_along_frames():
    t = np.linspace(0, 1, 200)
    a = np.stack([2.5 + 1.5 * t, -1.0 + 0 * t, -3.0 + 6.5 * t], axis=1)
    b = decompose("YXY", compose("YXY", a))
    assert np.max(np.abs(np.diff(b, axis=0))) < 0.05
    assert np.allclose(b - b[0] + a[0], a, atol=1e-12)
    raw = decompose("YXY", compose("YXY", a), unwrap=False)
    assert np.all(np.abs(raw[:, [0, 2]]) <= np.pi)


def test_middle_entry_only_differs_on_nearly_orthonormal_matrices():
    r = compose("YXZ", _angles("YXZ", "isb", 100))
    assert np.allclose(decompose("YXZ", r, middle="entry"), decompose("YXZ", r), atol=1e-12)
    # the 4-digit published matrix of Song 2018 (orthonormal to 1e-4)
    from musclefit.girdle.song2018 import R_S2

    e = decompose("YXZ", R_S2, middle="entry")
    t = decompose("YXZ", R_S2)
    assert e[1] == pytest.approx(np.arcsin(-R_S2[1, 2]), abs=0) and abs(e[1] - t[1]) > 1e-6
    assert np.array_equal(e[[0, 2]], t[[0, 2]])


def test_errors():
    with pytest.raises(ValueError, match="unknown Euler sequence"):
        compose("XYZ", [0, 0, 0])
    with pytest.raises(ValueError, match="unknown Euler sequence"):
        decompose("ZXZ", np.eye(3))
    with pytest.raises(ValueError, match="no branch 'positive'"):
        decompose("YXZ", np.eye(3), branch="positive")
    with pytest.raises(ValueError, match="middle must be"):
        decompose("YXZ", np.eye(3), middle="acos")
    with pytest.raises(ValueError, match="axis must be"):
        elementary("W", 0.1)
    with pytest.raises(ValueError, match="3 columns"):
        compose("YXY", [0.1, 0.2])
    with pytest.raises(ValueError, match="3 entries"):
        rot_xyz([0.1, 0.2])
    with pytest.raises(ValueError, match="three axes"):
        ca_compose("XY", [0.1, 0.2])


# --------------------------------------------------------------------------- CasADi
def _num(f, *args):
    """Evaluate a CasADi expression builder numerically through an SX Function."""
    syms = [ca.SX.sym(f"x{i}", *(np.shape(a) or (1,))) for i, a in enumerate(args)]
    F = ca.Function("f", syms, [f(*syms)])
    return np.array(F(*[np.asarray(a, float) for a in args]))


@pytest.mark.parametrize("k,f", [(0, ca_rot_x), (1, ca_rot_y), (2, ca_rot_z)])
def test_casadi_elementary_matches_numpy(k, f):
    for t in RNG.uniform(-4, 4, 10):
        assert np.array_equal(_num(f, t), elementary("XYZ"[k], t))
        assert np.array_equal(np.array(f(t)), elementary("XYZ"[k], t))  # float in, DM out
        assert np.array_equal(_num(lambda a: ca_elementary("xyz"[k], a), t), elementary("XYZ"[k], t))


@pytest.mark.parametrize("seq", [*SEQUENCES, "ZXZ", "XYZ"])
def test_casadi_compose_matches_numpy(seq):
    for a in RNG.uniform(-np.pi, np.pi, (10, 3)):
        ref = _product(seq, a)
        assert np.allclose(_num(lambda v: ca_compose(seq, v), a), ref, atol=1e-15)
        mx = ca.MX.sym("a", 3)
        assert np.allclose(np.array(ca.Function("g", [mx], [ca_compose(seq, mx)])(a)), ref, atol=1e-15)
        assert np.allclose(np.array(ca_compose(seq, list(a))), ref, atol=1e-15)  # numbers in
        if seq in SEQUENCES:
            assert np.allclose(ref, compose(seq, a), atol=1e-15)


def test_casadi_rot_xyz_and_skew_match_numpy():
    for a in RNG.uniform(-np.pi, np.pi, (10, 3)):
        assert np.allclose(_num(ca_rot_xyz, a), rot_xyz(a), atol=1e-15)
        assert np.array_equal(_num(ca_skew, a), skew(a))
        assert np.array_equal(np.array(ca_skew(ca.DM(a))), skew(a))


def test_casadi_axis_angle_matches_numpy():
    for axis, t in zip(RNG.normal(size=(10, 3)), RNG.uniform(-4, 4, 10)):
        ref = axis_angle(axis, t)
        assert np.allclose(_num(lambda x, u=axis: ca_axis_angle(u, x), t), ref, atol=1e-15)  # constant axis
        assert np.allclose(_num(ca_axis_angle, axis, t), ref, atol=1e-15)  # symbolic axis
        assert np.allclose(np.array(ca_axis_angle(axis, t)), ref, atol=1e-15)


def test_casadi_axis_angle_derivatives_against_finite_differences():
    h = 1e-6
    for axis, t in zip(RNG.normal(size=(8, 3)), RNG.uniform(-4, 4, 8)):
        th = ca.SX.sym("t")
        ax = ca.SX.sym("u", 3)
        R = ca.reshape(ca_axis_angle(axis, th), 9, 1)
        dR = np.array(ca.Function("d", [th], [ca.jacobian(R, th)])(t)).reshape(3, 3, order="F")
        fd = (axis_angle(axis, t + h) - axis_angle(axis, t - h)) / (2 * h)
        assert np.allclose(dR, fd, atol=1e-9)
        u = axis / np.linalg.norm(axis)
        assert np.allclose(dR, skew(u) @ axis_angle(axis, t), atol=1e-14)  # dR/dt = [u]x R
        d2 = np.array(ca.Function("d2", [th], [ca.jacobian(ca.jacobian(R, th), th)])(t)).reshape(3, 3, order="F")
        fd2 = (axis_angle(axis, t + 1e-4) - 2 * axis_angle(axis, t) + axis_angle(axis, t - 1e-4)) / 1e-8
        assert np.allclose(d2, fd2, atol=1e-6)
        # with respect to a symbolic axis (normalised inside)
        Ra = ca.reshape(ca_axis_angle(ax, t), 9, 1)
        J = np.array(ca.Function("j", [ax], [ca.jacobian(Ra, ax)])(axis))
        for k in range(3):
            e = np.eye(3)[k] * h
            fdk = (axis_angle(axis + e, t) - axis_angle(axis - e, t)).reshape(-1, order="F") / (2 * h)
            assert np.allclose(J[:, k], fdk, atol=1e-8)


# --------------------------------------------------------------------------- the old homes
def test_old_names_are_the_spatial_functions():
    from musclefit import osim, statics
    from musclefit.girdle import _rot
    from musclefit.model import shoulder
    from musclefit.motion import euler
    from musclefit.wrapping import xyz_body_rotation

    assert euler.compose is compose and euler.decompose is decompose and euler.elementary is elementary
    assert euler.SEQUENCES == SEQUENCES and euler.SINGULAR_TOL == SINGULAR_TOL
    assert osim.rot_xyz is rot_xyz and osim.axis_angle is axis_angle
    assert statics.skew is skew and statics.axis_angle is axis_angle
    assert shoulder.ca_axis_angle is ca_axis_angle and shoulder.rot_xyz is rot_xyz
    assert _rot.rot_x is ca_rot_x and _rot.rot_y is ca_rot_y and _rot.rot_z is ca_rot_z
    a = RNG.uniform(-np.pi, np.pi, 3)
    assert np.array_equal(xyz_body_rotation(a), rot_xyz(a))
    s = ca.SX.sym("a", 3)
    assert np.allclose(np.array(ca.Function("f", [s], [xyz_body_rotation(s)])(a)), rot_xyz(a), atol=1e-15)
    r = compose("YXZ", a)
    assert _rot.euler_yxz(r) == tuple(float(x) for x in decompose("YXZ", r, middle="entry"))
    r = compose("YXY", [0.3, 0.8, -0.2])
    assert np.allclose(_rot.euler_yxy(r), [0.3, 0.8, -0.2], atol=1e-14)  # Song 2018's branch: b > 0
    assert np.array_equal(_rot.np_rot("y", 0.3), elementary("Y", 0.3))


def test_numpy_half_does_not_import_casadi():
    import subprocess
    import sys

    code = ("import sys, musclefit.spatial as s; s.decompose('YXY', s.compose('YXY', [0.1, -0.2, 0.3])); "
            "print('casadi' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=str(__import__('pathlib').Path(sp.__file__).resolve().parents[1]))
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------- Davenport angles
def test_davenport_matches_scipy_and_reconstructs():
    """spatial.davenport (no scipy import) against scipy's as_davenport: DAS4's joint axes and
    random orthogonal axis pairs; every set rebuilds its rotation; the gimbal lock gives 0 third."""
    from scipy.spatial.transform import Rotation

    from musclefit import spatial

    rng = np.random.default_rng(7)
    R = Rotation.random(500, random_state=11).as_matrix()
    sets = [np.eye(3)[[1, 2, 0]], np.eye(3)[[1, 2, 1]]]  # YZX (SC, AC) and YZY (GH)
    for k in range(30):
        Q = Rotation.random(random_state=100 + k).as_matrix()
        t = rng.uniform(-np.pi, np.pi)
        sets.append(np.array([Q[:, 0], Q[:, 1], np.cos(t) * Q[:, 0] + np.sin(t) * np.cross(Q[:, 0], Q[:, 1])]))
    for axes in sets:
        a = spatial.davenport(R, axes)
        b = Rotation.from_matrix(R).as_davenport(axes, "intrinsic", suppress_warnings=True)
        assert np.abs((a - b + np.pi) % (2 * np.pi) - np.pi).max() < 1e-12
        back = np.stack([spatial.axis_angle(axes[0], x) @ spatial.axis_angle(axes[1], y) @ spatial.axis_angle(axes[2], z)
                         for x, y, z in a])
        assert np.abs(back - R).max() < 1e-12
    lock = spatial.axis_angle((0, 1, 0), 0.3) @ spatial.axis_angle((0, 1, 0), 0.4)
    assert np.allclose(spatial.davenport(lock[None], sets[1]), [[0.7, 0.0, 0.0]])
    q = spatial.quaternions(R)
    assert np.abs(np.abs(np.sum(q * Rotation.from_matrix(R).as_quat(), axis=1)) - 1.0).max() < 1e-12
    with pytest.raises(ValueError, match="orthogonal"):
        spatial.davenport(R, np.array([[1, 0, 0], [1, 1, 0], [0, 0, 1.0]]))
