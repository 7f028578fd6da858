"""Symbolic forward kinematics of an .osim model (``musclefit.model.osim_kinematics``), against OpenSim 4.6.

Fast tests (no OpenSim): CustomJoint transforms and body chains against the reader's numpy
``Joint.transform`` / ``OsimModel.body_transform``; the ScapulothoracicJoint's geometry (joint
origin on the ellipsoid, winging about a fixed line); OpenSim's SimmSpline and piecewise-linear
evaluation; SX and MX; ConditionalPathPoints; refusals.

OpenSim tests (``slow``; skipped when ``import opensim`` fails in a child process). OpenSim runs
in children (it cannot share a process with casadi): ``musclefit.crosscheck._opensim_bodies``
(body and wrap-object transforms, path points, current paths) and the ``geometry`` command of
``musclefit.crosscheck.opensim_ref`` (lengths, ``computeMomentArm``, finite differences, current
path points). Models: Seth 2019 (``seth2019_TSM_subject_noWeight.osim``) and das4_v4.

What is compared, and what OpenSim does that is *not* reproduced (each measured here):

* Body poses, wrap-object poses, path points (fixed, moving, conditional activity): exact
  (1e-9 m / 1e-9; measured ~1e-15).
* Muscle-tendon lengths on 40 frames of the shipped Seth IK trials, with musclefit's wrapping
  (``cylinder_method="opensim"``): exact (1e-9 m; measured 5e-15 m) where no wrap or one sphere
  or cylinder of a single-PathWrap path acts. One cylinder acting in a path with two PathWraps
  (TeresMajor, Infraspinatus, Subscapularis): OpenSim then iterates the cylinder's tangent
  points, musclefit takes the taut helix, which is never longer and within 0.01 mm (measured
  0.0065 mm). Where the thorax (or another) *ellipsoid* wraps: within 1.5 mm, measured 0.5 mm
  (musclefit takes the shortest planar section, OpenSim a heuristic plane; the 1.5 mm is the
  worst case measured on das4's serratus, ``musclefit/wrapping/single.py`` item 3).
  Where *two wrap objects* act (Infraspinatus: cylinder ``Infra`` + ellipsoid ``hheadInfra``;
  Subscapularis: cylinder ``Subscapuralis`` + sphere ``hhead``), OpenSim's reported length is
  not the length of its own path: ``GeometryPath.getLength`` equals the straight parts of its
  current path plus the ``PathWrapPoint.getWrapLength`` arcs, but those arcs are shorter than
  the arcs between its own tangent points (e.g. 7.30 mm reported against 8.50 mm on the
  ``Infra`` cylinder), so OpenSim is up to 5.5 mm short. musclefit's length agrees with the
  geometric length of OpenSim's own path (its tangent points, arcs recomputed) to 0.1 mm; that
  is what is asserted, and the reported difference is bounded (6 mm) to catch a change.
* Moment arms ``-dL/dq`` (CasADi jacobian), 9 shoulder coordinates: equal to OpenSim's central
  differences of its own lengths (1e-6 rad steps) wherever the lengths are exact. OpenSim's
  ``computeMomentArm`` is not ``-dL/dq`` of its coordinates, for three reasons found here:
  1. it projects onto the constraints (``MomentArmSolver::computeCouplingVector``): with the AC
     PointConstraint enforced the scapula's and clavicle's moment arms change by up to ~0.37 m;
     compared on a copy of the model with ``<isEnforced>false</isEnforced>``;
  2. it returns the generalised force of Simbody's generalised *speeds*; for the Ellipsoid
     mobiliser of the ScapulothoracicJoint these are the angular velocity in the F frame, not
     the Euler-angle rates: ``r_u = -dL/dq E(q)^-1`` with
     ``E = [e_x, R_x(q1) e_y, R_x(q1) R_y(q2) e_z]`` (``w = E qdot``);
  3. ``GeometryPath::produceForces`` adds a MovingPathPoint's work ``dP/dq . F`` only on
     segments whose other end is on a different body, so the motion of the Latissimus moving
     points relative to the thorax along thorax-thorax segments is missed (3.9 mm at
     shoulder_elv); the missing term is ``d/dq`` of those segments' lengths.
  With 1-3 applied, computeMomentArm agrees to 1e-9 m wherever the lengths are exact (measured
  2e-16 m). Over ellipsoid wraps it differs by up to ~19 mm (OpenSim's moment arm follows its
  segment directions over a planar section that is not the shortest, single.py item 3), over
  two wraps by ~3 mm; those are reported, not asserted.
"""
from __future__ import annotations

import dataclasses
import itertools
import time

import casadi as ca
import numpy as np
import pytest
from conftest import DAS4, SETH

from musclefit.errors import ModelFileError
from musclefit.model.osim_kinematics import (
    OsimKinematics,
    osim_function_expr,
    simm_spline_coefficients,
)
from musclefit.osim import OsimFunction, PathPoint, read_osim
from musclefit.spatial import ca_rot_x, ca_rot_y

SHOULDER = ["clav_prot", "clav_elev", "scapula_abduction", "scapula_elevation", "scapula_upward_rot",
            "scapula_winging", "plane_elv", "shoulder_elv", "axial_rot"]
N_POSTURES = 40
TIGHT = 1e-9   # m, and rotation entries


@pytest.fixture(scope="module")
def seth():
    return read_osim(SETH)


@pytest.fixture(scope="module")
def kin(seth):
    return OsimKinematics(seth)


def _num(x):
    return np.array(ca.DM(x), dtype=float)


# =========================================================================== fast
def test_api_and_coordinates(seth, kin):
    assert kin.coordinate_names == tuple(seth.coordinates())
    assert kin.body_names == ("ground", "thorax", "clavicle", "scapula", "humerus", "ulna", "radius", "hand")
    assert kin.motion_type("ground_thorax_tx") == "translational"
    assert kin.motion_type("scapula_winging") == "rotational"
    sub = OsimKinematics(seth, ["shoulder_elv", "clav_elev"])
    assert sub.coordinate_names == ("shoulder_elv", "clav_elev")
    full = kin.evaluate_poses(kin.default_q())
    part = sub.evaluate_poses(sub.default_q())
    for b in kin.body_names:
        assert np.allclose(full[b][0], part[b][0], atol=1e-15) and np.allclose(full[b][1], part[b][1], atol=1e-15)
    with pytest.raises(ModelFileError, match="unknown coordinate"):
        OsimKinematics(seth, ["shoulder_elevation"])
    with pytest.raises(ValueError):
        kin.poses(np.zeros(3))


@pytest.mark.parametrize("path", [SETH, DAS4], ids=["seth", "das4"])
def test_custom_joint_transforms_match_reader(path):
    """Every CustomJoint against the reader's numpy ``Joint.transform``, random values."""
    m = read_osim(path)
    k = OsimKinematics(m)
    rng = np.random.default_rng(11)
    n = 0
    for j in m.joints:
        if j.type == "ScapulothoracicJoint":
            continue
        if any(ax.function.kind in ("spline", "piecewise") for ax in j.axes):
            continue  # the reader evaluates these differently from OpenSim (see the module doc)
        for _ in range(5):
            vals = {c.name: float(v) for c, v in zip(j.coordinates, rng.uniform(-1.5, 1.5, len(j.coordinates)))}
            full = {**{c: float(v.default) for c, v in m.coordinates().items()}, **vals}
            R, p = k.joint_transform(j, full)
            T = j.transform(vals)
            assert np.abs(_num(R) - T[:3, :3]).max() < 1e-14
            assert np.abs(_num(p).ravel() - T[:3, 3]).max() < 1e-14
            n += 1
    assert n >= 25


def test_body_chains_match_reader_except_below_scapulothoracic(seth):
    k = OsimKinematics(seth)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = rng.uniform(-1, 1, k.n_q)
        E = k.evaluate_poses(q)
        for b in ("thorax", "clavicle"):
            T = seth.body_transform(b, dict(zip(k.coordinate_names, q)))
            assert np.abs(E[b][0] - T[:3, :3]).max() < 1e-14 and np.abs(E[b][1] - T[:3, 3]).max() < 1e-14


def _st_joint(model):
    return next(j for j in model.joints if j.type == "ScapulothoracicJoint")


def test_scapulothoracic_joint_origin_stays_on_ellipsoid(seth, kin):
    """With the winging origin at 0 (Seth), the child frame origin is on the ellipsoid of radii
    ``thoracic_ellipsoid_radii_x_y_z`` about the parent offset frame, for any coordinates; and
    the origin in ground follows from the parent offset frame (its centre)."""
    j = _st_joint(seth)
    r = np.array(j.extra["ellipsoid_radii"])
    assert j.extra["winging_axis_origin"] == (0.0, 0.0)
    rng = np.random.default_rng(2)
    base = kin.values(kin.default_q())
    worst = 0.0
    for q4 in rng.uniform(-np.pi, np.pi, (200, 4)):
        vals = {**base, **{c.name: float(v) for c, v in zip(j.coordinates, q4)}}
        R, p = kin.joint_transform(j, vals)
        p = _num(p).ravel()
        worst = max(worst, abs(np.sum((p / r) ** 2) - 1.0))
        R = _num(R)
        assert np.abs(R @ R.T - np.eye(3)).max() < 1e-14 and np.linalg.det(R) == pytest.approx(1.0)
    assert worst < 1e-14
    # ... but the joint's z axis (Simbody's "normal") is not the surface normal there, but at
    # the poles: Simbody places M at s * n for M_z = n, the normal point only on a sphere
    vals = {**base, **{c.name: v for c, v in zip(j.coordinates, (0.5, 0.4, 0.0, 0.0))}}
    R, p = kin.joint_transform(j, vals)
    normal = _num(p).ravel() / r**2
    cosang = _num(R)[:, 2] @ normal / np.linalg.norm(normal)
    assert 0.02 < np.arccos(cosang) < 0.5
    # at q = 0 the joint frame is the parent offset frame moved to the ellipsoid's +z pole
    R0, p0 = kin.joint_transform(j, {**base, **{c.name: 0.0 for c in j.coordinates}})
    assert np.allclose(_num(R0), np.eye(3), atol=1e-15)
    assert np.allclose(_num(p0).ravel(), [0, 0, r[2]], atol=1e-15)
    # abduction (about F's x = the offset frame's y) moves the origin in the offset x-z plane
    _, pa = kin.joint_transform(j, {**base, **{c.name: v for c, v in zip(j.coordinates, (0.3, 0, 0, 0))}})
    pa = _num(pa).ravel()
    assert abs(pa[1]) < 1e-15 and pa[0] > 0
    # in ground: child origin = ground pose of the parent offset frame applied to p
    P = kin.poses(kin.default_q())
    Rt, pt = P["thorax"]
    Rs, ps = P["scapula"]
    cf = j.child
    origin_child = _num(ps).ravel() + _num(Rs) @ np.array(cf.translation)
    _, pj = kin.joint_transform(j, base)
    from musclefit.spatial import rot_xyz
    expect = _num(pt).ravel() + _num(Rt) @ (np.array(j.parent.translation) + rot_xyz(j.parent.orientation) @ _num(pj).ravel())
    assert np.abs(origin_child - expect).max() < 1e-15


def test_scapulothoracic_winging_rotates_about_its_axis(seth, kin):
    """Winging turns the child frame about the line through (o_x, o_y, 0) along
    (-sin w, cos w, 0) of the intermediate frame: points of that line do not move."""
    j0 = _st_joint(seth)
    o = (0.011, -0.007)
    w = 0.4
    j = dataclasses.replace(j0, extra={**j0.extra, "winging_axis_origin": o, "winging_axis_direction": (w,)})
    base = kin.values(kin.default_q())
    d = np.array([-np.sin(w), np.cos(w), 0.0])
    line = [np.array([o[0], o[1], 0.0]) + t * d for t in (-0.05, 0.0, 0.03)]
    rng = np.random.default_rng(4)
    for q3 in rng.uniform(-1, 1, (5, 3)):
        seen = []
        for wing in (-0.6, 0.0, 0.9):
            vals = {**base, **{c.name: float(v) for c, v in zip(j.coordinates, (*q3, wing))}}
            R, p = kin.joint_transform(j, vals)
            seen.append([_num(p).ravel() + _num(R) @ x for x in line])
        assert np.abs(np.array(seen) - np.array(seen[0])).max() < 1e-15
        # a point off the line moves
        vals = {**base, **{c.name: float(v) for c, v in zip(j.coordinates, (*q3, 0.5))}}
        R, p = kin.joint_transform(j, vals)
        vals0 = {**base, **{c.name: float(v) for c, v in zip(j.coordinates, (*q3, 0.0))}}
        R0, p0 = kin.joint_transform(j, vals0)
        off = np.array([0.02, 0.0, 0.01])
        assert np.linalg.norm((_num(R) - _num(R0)) @ off + _num(p - p0).ravel()) > 1e-3


def test_simm_spline_and_piecewise_as_opensim():
    # SimmSpline end conditions use the cubic through the first / last four points, so data of
    # a cubic are reproduced exactly, inside and (linearly, with the end slope) outside.
    cubic = np.polynomial.Polynomial([0.3, -1.2, 0.7, 0.25])
    x = ca.SX.sym("x")
    for xs in (np.array([-1.0, -0.2, 0.5, 1.3]), np.array([-1.0, -0.6, -0.1, 0.2, 0.9, 1.1, 1.6])):
        f = OsimFunction("spline", (tuple(xs), tuple(cubic(xs))), 2.0)
        F = ca.Function("f", [x], [osim_function_expr(f, x)])
        for t in np.linspace(xs[0], xs[-1], 57):
            assert float(F(t)) == pytest.approx(2.0 * cubic(t), abs=1e-12)
        b, _, _ = simm_spline_coefficients(xs, cubic(xs))
        assert float(F(xs[0] - 0.5)) == pytest.approx(2.0 * (cubic(xs[0]) - 0.5 * b[0]), abs=1e-12)
        assert float(F(xs[-1] + 0.5)) == pytest.approx(2.0 * (cubic(xs[-1]) + 0.5 * b[-1]), abs=1e-12)
        assert b[0] == pytest.approx(cubic.deriv()(xs[0]), abs=1e-12)
    two = OsimFunction("spline", ((0.0, 2.0), (1.0, 2.0)))
    assert float(ca.Function("f", [x], [osim_function_expr(two, x)])(3.0)) == pytest.approx(2.5)
    # PiecewiseLinearFunction: linear extrapolation with the end segments' slopes (OpenSim),
    # not the clamping of numpy.interp
    pw = OsimFunction("piecewise", ((0.0, 1.0, 2.0), (0.0, 1.0, 3.0)))
    F = ca.Function("f", [x], [osim_function_expr(pw, x)])
    assert [float(F(t)) for t in (-1.0, 0.5, 1.5, 3.0)] == pytest.approx([-1.0, 0.5, 2.0, 5.0])
    poly = OsimFunction("polynomial", (2.0, -1.0, 0.5))
    assert float(ca.Function("f", [x], [osim_function_expr(poly, x)])(3.0)) == pytest.approx(15.5)
    with pytest.raises(ModelFileError, match="gcv"):
        osim_function_expr(OsimFunction("gcv", ((0.0,), (1.0,))), x, "joint 'j' rotation1")


def test_sx_and_mx_agree(kin, seth):
    rng = np.random.default_rng(8)
    q = rng.uniform(-0.5, 0.5, kin.n_q)
    outs = {}
    for sym in (ca.SX, ca.MX):
        qs = sym.sym("q", kin.n_q)
        P = kin.poses(qs)
        pts = kin.path_points("LatissimusDorsi_S", qs, P)
        R, o = kin.wrap_pose("Thorax", P)
        f = ca.Function("f", [qs], [P["hand"][0], P["hand"][1], ca.horzcat(*[p.position for p in pts]), R, o])
        outs[sym.__name__] = [np.array(v) for v in f(q)]
    for a, b in zip(outs["SX"], outs["MX"]):
        assert np.abs(a - b).max() < 1e-15
    E = kin.evaluate_poses(q)
    assert np.abs(E["hand"][0] - outs["SX"][0]).max() < 1e-15


def test_moving_point_coordinate_is_clamped(kin, seth):
    """MovingPathPoint evaluates its functions at the coordinate clamped to its range (OpenSim)."""
    i = kin.coordinate_names.index("shoulder_elv")
    _lo, hi = kin.ranges()[i]
    q = kin.default_q()
    at = []
    for v in (hi, hi + 0.4):
        q = q.copy()
        q[i] = v
        P = kin.poses(q)
        pts = kin.path_points("LatissimusDorsi_S", q, P)
        at.append(_num(pts[2].position).ravel())  # a moving point on the thorax
    assert np.abs(at[0] - at[1]).max() < 1e-15


def _with_conditional(model, muscle, coordinate, rng_):
    """A copy of ``model`` where ``muscle`` gets a ConditionalPathPoint between its first two points."""
    m = model.muscle(muscle)
    p0 = m.points[0]
    mid = PathPoint("cond", "conditional", p0.body,
                    tuple(np.array(p0.location) + np.array([0.0, 0.03, 0.02])), coordinate=coordinate, range=rng_)
    new = dataclasses.replace(m, points=(p0, mid) + m.points[1:])
    return dataclasses.replace(model, muscles=tuple(new if x.name == muscle else x for x in model.muscles)), new


def test_conditional_path_point_selects_the_path(seth):
    model, mus = _with_conditional(seth, "Coracobrachialis", "shoulder_elv", (0.2, 0.8))
    k = OsimKinematics(model)
    q = ca.SX.sym("q", k.n_q)
    P = k.poses(q)
    L = ca.Function("L", [q], [k.muscle_length(mus, q, P)])
    acts = ca.Function("a", [q], [ca.vertcat(*[ca.DM(p.active) if isinstance(p.active, float) else p.active
                                               for p in k.path_points(mus, q, P)])])
    plain = OsimKinematics(seth)
    i = k.coordinate_names.index("shoulder_elv")
    for v, on in ((0.1, False), (0.2 - 0.5e-5, True), (0.5, True), (0.8 + 0.5e-5, True), (0.81, False)):
        qq = k.default_q()
        qq[i] = v
        assert np.array(acts(qq)).ravel().tolist() == [1.0, float(on), 1.0]
        pts = [p for p in k.path_points(mus, qq) if p.active == 1.0]
        X = [_num(p.position).ravel() for p in pts]
        expect = sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(X))
        assert float(L(qq)) == pytest.approx(expect, abs=1e-14)
        if not on:
            assert float(L(qq)) == pytest.approx(float(plain.muscle_length("Coracobrachialis", qq)), abs=1e-14)
    # held at its default (not an input) the activity is a number and muscle_path works
    k2 = OsimKinematics(model, [c for c in k.coordinate_names if c != "shoulder_elv"])
    assert isinstance(k2.path_points(mus, k2.default_q())[1].active, float)
    k2.muscle_path(mus, k2.default_q())
    with pytest.raises(ModelFileError, match="ConditionalPathPoint"):
        k.muscle_path(mus, q, P)


def test_ac_point_constraint_holds_at_the_ik_frames(kin):
    """The shipped IK solutions satisfy the AC PointConstraint (OpenSim enforced it), random
    postures do not: a check of the kinematics on the scapula and clavicle without OpenSim."""
    gaps = [np.linalg.norm(_num(kin.point_constraint_errors(kin.poses(q))["AC"])) for q in _ik_postures(kin, 40, 1)]
    assert max(gaps) < 1e-5 and np.median(gaps) < 1e-7
    far = [np.linalg.norm(_num(kin.point_constraint_errors(kin.poses(q))["AC"]))
           for q in _random_postures(kin, 10, 1, True)]
    assert min(far) > 1e-2


def test_refusals(seth, kin):
    with pytest.raises(ModelFileError, match="midpoint"):
        kin.muscle_length("SerratusAnterior_I", kin.default_q())
    kin.muscle_length("SerratusAnterior_I", kin.default_q(), any_wrap_method=True)
    # a function kind the kinematics does not evaluate, named with its joint and axis
    j = next(j for j in seth.joints if j.name == "GlenoHumeral")
    ax = dataclasses.replace(j.axes[0], function=OsimFunction("gcv", ((0.0,), (1.0,))))
    bad = dataclasses.replace(seth, joints=tuple(dataclasses.replace(x, axes=(ax,) + x.axes[1:]) if x is j else x
                                                 for x in seth.joints))
    with pytest.raises(ModelFileError, match="GlenoHumeral.*rotation1.*gcv"):
        OsimKinematics(bad)
    das = read_osim(DAS4)
    kd = OsimKinematics(das)
    torus_user = next(m for m in das.muscles if any(das.wrap_objects[w.object].type == "torus" for w in m.wraps))
    with pytest.raises(ModelFileError, match="torus"):
        kd.muscle_length(torus_user, kd.default_q())


# =========================================================================== OpenSim
@pytest.fixture(scope="module")
def need_opensim():
    from musclefit.crosscheck import opensim_available

    if not opensim_available():
        pytest.skip("`import opensim` fails in a child process (pip install musclefit[opensim])")


def _random_postures(k: OsimKinematics, n: int, seed: int, thorax_moved: bool) -> np.ndarray:
    r = k.ranges()
    Q = np.random.default_rng(seed).uniform(r[:, 0], r[:, 1], (n, k.n_q))
    if not thorax_moved:
        for i, c in enumerate(k.coordinate_names):
            if c.startswith("ground_thorax"):
                Q[:, i] = 0.0
    return Q


def _dicts(names, Q):
    return [dict(zip(names, map(float, q))) for q in Q]


def _pose_errors(k, ref, Q):
    E = k.evaluate_poses(Q)
    errs = {}
    for i, b in enumerate(ref["bodies"]):
        errs[b] = (np.abs(E[b][0] - ref["R"][:, i]).max(), np.abs(E[b][1] - ref["p"][:, i]).max())
    return errs


@pytest.mark.slow
@pytest.mark.opensim
@pytest.mark.parametrize("thorax_moved", [False, True], ids=["thorax-fixed", "thorax-moved"])
def test_body_and_wrap_poses_match_opensim(need_opensim, kin, thorax_moved):
    from musclefit.crosscheck._opensim_bodies import opensim_body_poses

    Q = _random_postures(kin, N_POSTURES, 20261 + thorax_moved, thorax_moved)
    ref = opensim_body_poses(SETH, _dicts(kin.coordinate_names, Q), muscles=[])
    assert np.allclose(ref["q"], Q[:, [kin.coordinate_names.index(c) for c in ref["coordinates"]]], atol=0)
    errs = _pose_errors(kin, ref, Q)
    assert set(errs) == set(kin.body_names) - {"ground"}
    worst_R = max(e[0] for e in errs.values())
    worst_p = max(e[1] for e in errs.values())
    print(f"\nSeth body poses ({'thorax moved' if thorax_moved else 'thorax fixed'}), {N_POSTURES} postures: "
          f"worst rotation entry {worst_R:.2e}, worst origin {worst_p:.2e} m; per body "
          + ", ".join(f"{b} {max(e):.1e}" for b, e in errs.items()))
    assert worst_R < TIGHT and worst_p < TIGHT
    wR = wp = 0.0
    for n, q in enumerate(Q):
        P = kin.poses(q)
        for i, w in enumerate(ref["wraps"]):
            R, o = kin.wrap_pose(w, P)
            wR = max(wR, np.abs(_num(R) - ref["wrap_R"][n, i]).max())
            wp = max(wp, np.abs(_num(o).ravel() - ref["wrap_p"][n, i]).max())
    print(f"Seth wrap-object poses ({len(ref['wraps'])} objects): worst rotation entry {wR:.2e}, origin {wp:.2e} m")
    assert wR < TIGHT and wp < TIGHT


def _point_function(k: OsimKinematics, muscles):
    q = ca.SX.sym("q", k.n_q)
    P = k.poses(q)
    pos, act, meta = [], [], []
    for mu in muscles:
        for gp in k.path_points(mu, q, P):
            pos.append(gp.position)
            act.append(ca.DM(gp.active) if isinstance(gp.active, float) else gp.active)
            meta.append((mu.name, gp.name, gp.body))
    return ca.Function("points", [q], [ca.horzcat(*pos), ca.vertcat(*act)]), meta


def _points_vs_child(k, ref, Q, muscles):
    f, meta = _point_function(k, muscles)
    assert list(zip(ref["point_muscle"], ref["point_name"], ref["point_body"])) == meta
    worst, mismatch = 0.0, 0
    for n, q in enumerate(Q):
        X, A = f(q)
        worst = max(worst, np.abs(np.array(X).T - ref["points"][n]).max())
        mismatch += int(np.sum((np.array(A).ravel() > 0.5) != ref["point_active"][n]))
    return worst, mismatch


@pytest.mark.slow
@pytest.mark.opensim
def test_path_points_match_opensim(need_opensim, seth, kin):
    """Every PathPointSet point of the 33 Seth muscles (5 MovingPathPoints), at random postures and
    at postures with shoulder_elv outside its range (the moving points clamp it); then the active
    points against the ``geometry`` command's current paths, where they must appear in order
    (the other points being wrap tangent points, in pairs, on bodies carrying the muscle's wraps)."""
    from musclefit.crosscheck import opensim_muscle_geometry
    from musclefit.crosscheck._opensim_bodies import opensim_body_poses

    Q = _random_postures(kin, N_POSTURES, 777, True)
    i = kin.coordinate_names.index("shoulder_elv")
    lo, hi = kin.ranges()[i]
    extra = np.repeat(kin.default_q()[None], 4, axis=0)
    extra[:, i] = [lo - 0.3, lo - 0.01, hi + 0.01, hi + 0.5]
    Q = np.vstack([Q, extra])
    ref = opensim_body_poses(SETH, _dicts(kin.coordinate_names, Q), wraps=False)
    worst, mismatch = _points_vs_child(kin, ref, Q, seth.muscles)
    n_moving = sum(p.kind == "moving" for m in seth.muscles for p in m.points)
    print(f"\nSeth path points ({len(ref['point_name'])} points, {n_moving} moving) at {len(Q)} postures: "
          f"worst {worst:.2e} m")
    assert n_moving == 5
    assert worst < TIGHT and mismatch == 0

    geo = opensim_muscle_geometry(SETH, list(kin.coordinate_names), Q[:12], with_path_points=True,
                                  moment_arm_coords=["shoulder_elv"])
    f, _meta = _point_function(kin, seth.muscles)
    counts, P, B = geo["path_point_count"], geo["path_points"], geo["path_point_body"]
    off, worst2 = 0, 0.0
    for n, q in enumerate(Q[:12]):
        X = np.array(f(q)[0]).T
        start = 0
        for j, mu in enumerate(seth.muscles):
            ours = [X[start + t] for t in range(len(mu.points))]
            start += len(mu.points)
            theirs, bodies = P[off:off + counts[n, j]], B[off:off + counts[n, j]]
            off += counts[n, j]
            pos, extra_idx = 0, []
            for t, x in enumerate(theirs):
                if pos < len(ours) and np.abs(x - ours[pos]).max() < TIGHT:
                    worst2 = max(worst2, np.abs(x - ours[pos]).max())
                    pos += 1
                else:
                    extra_idx.append(t)
            assert pos == len(ours), (mu.name, n)
            assert len(extra_idx) % 2 == 0
            wrap_bodies = {seth.wrap_objects[w.object].body for w in mu.wraps}
            assert {bodies[t] for t in extra_idx} <= wrap_bodies
    print(f"Seth path points against the geometry command's current paths (12 postures): worst {worst2:.2e} m")


@pytest.mark.slow
@pytest.mark.opensim
def test_das4_body_poses_and_path_points_match_opensim(need_opensim):
    """das4_v4: 30 CustomJoints with massless bodies, SimmSplines of up to 6 knots and a
    PiecewiseLinearFunction used outside its knots (moving points), a ConditionalPathPoint."""
    from musclefit.crosscheck._opensim_bodies import opensim_body_poses

    m = read_osim(DAS4)
    k = OsimKinematics(m)
    r = k.ranges()
    r = np.where(np.abs(r) > 100, np.sign(r) * 1.0, r)  # unbounded translations: +-1 m
    Q = np.random.default_rng(31).uniform(r[:, 0], r[:, 1], (30, k.n_q))
    ref = opensim_body_poses(DAS4, _dicts(k.coordinate_names, Q), wraps=False)
    errs = _pose_errors(k, ref, Q)
    worst = max(max(e) for e in errs.values())
    pw, mismatch = _points_vs_child(k, ref, Q, m.muscles)
    inactive = int((~ref["point_active"]).sum())
    print(f"\ndas4 ({len(errs)} bodies, {len(ref['point_name'])} path points) at 30 postures: worst pose entry "
          f"{worst:.2e}, worst path point {pw:.2e} m, conditional point inactive in {inactive} postures")
    assert worst < TIGHT and pw < TIGHT and mismatch == 0 and 0 < inactive < 30


# --------------------------------------------------------------------------- lengths, moment arms
def _ik_postures(k: OsimKinematics, n: int, seed: int) -> np.ndarray:
    """``n`` frames drawn from the shipped Seth IK trials (rotations converted to rad)."""
    from musclefit.crosscheck import read_storage
    from musclefit.sources import SETH_IK

    frames = []
    for f in sorted(SETH_IK.glob("*.mot")):
        cols, data, head = read_storage(f)
        X = data[:, [cols.index(c) for c in k.coordinate_names]].astype(float)
        if head.get("inDegrees", "no").strip().lower() == "yes":
            for j, c in enumerate(k.coordinate_names):
                if k.motion_type(c) == "rotational":
                    X[:, j] = np.deg2rad(X[:, j])
        frames.append(X)
    F = np.vstack(frames)
    return F[np.random.default_rng(seed).choice(len(F), n, replace=False)]


def _ellipsoid_plane_arc(dims, T1, T2, P, S):
    """Arc between two surface points of an ellipsoid in the plane through them and P (OpenSim's
    wrap path is a planar section through P and S); of the two arcs, the one nearer the chord PS."""
    abc = np.asarray(dims, float)
    u1, u2, up = T1 / abc, T2 / abc, P / abc
    n = np.cross(u1 - up, u2 - up)
    n /= np.linalg.norm(n)
    c = (n @ u1) * n
    e1 = u1 - c
    rho = np.linalg.norm(e1)
    e1 /= rho
    e2 = np.cross(n, e1)
    phi2 = np.arctan2((u2 - c) @ e2, (u2 - c) @ e1)
    best = None
    for span in (phi2 % (2 * np.pi), phi2 % (2 * np.pi) - 2 * np.pi):
        ph = np.linspace(0.0, span, 4001)
        X = abc * (c + rho * (np.cos(ph)[:, None] * e1 + np.sin(ph)[:, None] * e2))
        L = np.sum(np.linalg.norm(np.diff(X, axis=0), axis=1))
        dist = np.linalg.norm(X[2000] - 0.5 * (P + S))
        if best is None or dist < best[0]:
            best = (dist, L)
    return best[1]


def _geometric_length(model, k, poses, pts, wraps):
    """Length of OpenSim's own current path: straight parts plus the arcs between its tangent
    points, recomputed (sphere: great circle; cylinder: helix, short way; ellipsoid: planar)."""
    L = 0.0
    for i in range(len(pts) - 1):
        if wraps[i] and wraps[i] == wraps[i + 1]:
            w = model.wrap_objects[wraps[i]]
            R, o = k.wrap_pose(w, poses)
            R, o = _num(R), _num(o).ravel()
            T1, T2 = R.T @ (pts[i] - o), R.T @ (pts[i + 1] - o)
            if w.type == "sphere":
                L += w.radius * np.arccos(np.clip(T1 @ T2 / np.linalg.norm(T1) / np.linalg.norm(T2), -1, 1))
            elif w.type == "cylinder":
                a = np.arccos(np.clip(T1[:2] @ T2[:2] / np.linalg.norm(T1[:2]) / np.linalg.norm(T2[:2]), -1, 1))
                L += np.hypot(w.radius * a, T2[2] - T1[2])
            else:
                L += _ellipsoid_plane_arc(w.dimensions, T1, T2, R.T @ (pts[i - 1] - o), R.T @ (pts[i + 2] - o))
        else:
            L += np.linalg.norm(pts[i + 1] - pts[i])
    return L


@pytest.fixture(scope="module")
def seth_geometry(need_opensim, seth, kin, tmp_path_factory):
    """Ours and OpenSim's lengths and moment arms at 40 IK frames; OpenSim with the AC
    constraint enforced and on a copy where it is not."""
    from musclefit.crosscheck import opensim_muscle_geometry
    from musclefit.crosscheck._opensim_bodies import opensim_body_poses

    t0 = time.perf_counter()
    Q = _ik_postures(kin, N_POSTURES, 20260)
    names = kin.coordinate_names
    q = ca.SX.sym("q", kin.n_q)
    P = kin.poses(q)
    Ls, flags, same = [], [], []
    for mu in seth.muscles:
        geo = kin.muscle_path(mu, q, P, cylinder_method="opensim", any_wrap_method=True)
        Ls.append(geo.length)
        flags.append(ca.vertcat(*geo.wraps, ca.DM.zeros(2 - len(geo.wraps))))
        # OpenSim's computeMomentArm misses a MovingPathPoint's motion on segments between two
        # points of one body (module docstring, item 3): the length of those segments
        pts = kin.path_points(mu, q, P)
        s = ca.DM(0.0)
        for a, b in itertools.pairwise(pts):
            if a.body == b.body and "moving" in (a.kind, b.kind):
                s = s + ca.norm_2(b.position - a.position)
        same.append(s)
    L, W, Ssame = ca.vertcat(*Ls), ca.horzcat(*flags).T, ca.vertcat(*same)
    sel = [names.index(c) for c in SHOULDER]
    J = ca.jacobian(L, q)
    MA = -J[:, sel]
    # OpenSim's generalised speeds of the ScapulothoracicJoint's Ellipsoid mobiliser: w_F = E qdot
    st = [names.index(c.name) for c in _st_joint(seth).coordinates[:3]]
    a, b = q[st[0]], q[st[1]]
    E = ca.horzcat(ca.DM([1, 0, 0]), ca.mtimes(ca_rot_x(a), ca.DM([0, 1, 0])),
                   ca.mtimes(ca.mtimes(ca_rot_x(a), ca_rot_y(b)), ca.DM([0, 0, 1])))
    MA_u = -ca.mtimes(J[:, st], ca.inv(E))
    f = ca.Function("geometry", [q], [L, MA, MA_u, ca.jacobian(Ssame, q)[:, sel], W])
    t_build = time.perf_counter() - t0
    out = [f(qq) for qq in Q]
    ours = {key: np.array([np.array(o[i]) for o in out]) for i, key in enumerate(("L", "MA", "MA_u", "same", "wraps"))}
    ours["L"] = ours["L"][:, :, 0]
    t_ours = time.perf_counter() - t0
    ref = opensim_muscle_geometry(SETH, list(names), Q, moment_arm_coords=SHOULDER, fd_step=1e-6)
    noac = tmp_path_factory.mktemp("seth_noac") / "seth_noAC.osim"
    text = SETH.read_text()
    assert text.count("<isEnforced>true</isEnforced>") == 1  # the AC PointConstraint only
    noac.write_text(text.replace("<isEnforced>true</isEnforced>", "<isEnforced>false</isEnforced>"))
    ref_noac = opensim_muscle_geometry(noac, list(names), Q, moment_arm_coords=SHOULDER)
    cur = opensim_body_poses(SETH, _dicts(names, Q), wraps=False)
    # OpenSim's current paths: geometric length and which wraps act
    cnt, CP, CW = cur["cpath_count"], cur["cpath_points"], cur["cpath_wrap"]
    L_geom = np.empty_like(ref["length"])
    os_wraps = np.empty(ref["length"].shape, dtype=object)
    off = 0
    for n, qq in enumerate(Q):
        poses = kin.poses(qq)
        for j in range(len(seth.muscles)):
            c = cnt[n, j]
            pts, wr = CP[off:off + c], CW[off:off + c]
            off += c
            L_geom[n, j] = _geometric_length(seth, kin, poses, pts, wr)
            os_wraps[n, j] = frozenset(x for x in wr if x)
    assert np.allclose(cur["length"], ref["length"], atol=1e-12)
    print(f"\n[seth_geometry] build {t_build:.1f} s, ours at {N_POSTURES} postures {t_ours - t_build:.1f} s, "
          f"OpenSim total {time.perf_counter() - t0 - t_ours:.1f} s")
    return {"Q": Q, "ours": ours, "ref": ref, "ref_noac": ref_noac, "L_geom": L_geom, "os_wraps": os_wraps, "model": seth}


def _classes(g):
    """Per (posture, muscle), from the wraps that act in either code:

    * ``exact``: none, or one sphere / cylinder in a path with a single PathWrap;
    * ``cylinder-iterated``: one cylinder, in a path with several PathWraps (OpenSim then
      iterates the cylinder's tangent points instead of solving them; musclefit takes the taut
      helix, so it is a few micrometres shorter);
    * ``ellipsoid``: one ellipsoid;
    * ``two``: two wrap objects act (in either code).
    """
    m = g["model"]
    n, nm = g["ref"]["length"].shape
    cls = np.empty((n, nm), dtype=object)
    for j, mu in enumerate(m.muscles):
        for k in range(n):
            ours = {mu.wraps[i].object for i in range(len(mu.wraps)) if g["ours"]["wraps"][k, j, i] > 0.5}
            both = ours | set(g["os_wraps"][k, j])
            if len(ours) > 1 or len(g["os_wraps"][k, j]) > 1 or len(both) > 1:
                cls[k, j] = "two"
            elif any(m.wrap_objects[w].type == "ellipsoid" for w in both):
                cls[k, j] = "ellipsoid"
            elif both and len(mu.wraps) > 1:
                cls[k, j] = "cylinder-iterated" if m.wrap_objects[next(iter(both))].type == "cylinder" else "exact"
            else:
                cls[k, j] = "exact"
    return cls


def _per_muscle(names, diff, cls=None):
    rows = []
    for j, name in enumerate(names):
        d = np.abs(diff[:, j]) if diff.ndim == 2 else np.abs(diff[:, j]).max(axis=1)
        rows.append(f"{name:26s} median {np.median(d) * 1e3:9.5f} worst {d.max() * 1e3:9.5f} mm"
                    + ("" if cls is None else "  " + ",".join(sorted(set(cls[:, j])))))
    return "\n".join(rows)


@pytest.mark.slow
@pytest.mark.opensim
def test_muscle_lengths_match_opensim(seth_geometry):
    g = seth_geometry
    names = [m.name for m in g["model"].muscles]
    L, Lref, Lgeom = g["ours"]["L"], g["ref"]["length"], g["L_geom"]
    cls = _classes(g)
    d = L - Lref
    print("\nSeth muscle-tendon lengths, ours - OpenSim, 40 IK frames:\n" + _per_muscle(names, d, cls))
    print("ours - geometric length of OpenSim's own path:\n" + _per_muscle(names, L - Lgeom))
    exact, cyl, ell, two = (cls == "exact"), (cls == "cylinder-iterated"), (cls == "ellipsoid"), (cls == "two")
    print(f"classes: exact {exact.sum()}, cylinder-iterated {cyl.sum()}, ellipsoid {ell.sum()}, two wraps {two.sum()}; "
          f"worst |dL| exact {np.abs(d[exact]).max():.2e} m, cylinder-iterated {np.abs(d[cyl]).max() * 1e3:.4f} mm "
          f"(ours - OpenSim in [{d[cyl].min() * 1e3:.4f}, {d[cyl].max() * 1e3:.4f}] mm), ellipsoid "
          f"{np.abs(d[ell]).max() * 1e3:.3f} mm, two wraps (reported) {np.abs(d[two]).max() * 1e3:.3f} mm, "
          f"two wraps (geometric) {np.abs((L - Lgeom)[two]).max() * 1e3:.3f} mm")
    assert exact.sum() > 0.5 * exact.size
    assert np.abs(d[exact]).max() < TIGHT
    # a taut helix is never longer than OpenSim's iterated tangent points, and close to them
    assert d[cyl].max() < TIGHT and np.abs(d[cyl]).max() < 1e-5
    # ellipsoid: the planar section differs (musclefit: the shortest plane; OpenSim: its
    # heuristic plane), measured up to 1.5 mm on the das4 serratus (musclefit/wrapping/single.py,
    # item 3) and 0.5 mm here
    assert np.abs(d[ell]).max() < 1.5e-3
    # two wraps: OpenSim's reported arcs are not those of its own tangent points; against its path:
    assert np.abs((L - Lgeom)[two]).max() < 0.1e-3
    assert np.abs(d[two]).max() < 6e-3
    # and where the codes agree, OpenSim's length is its straight parts plus its arcs, recomputed
    assert np.abs((Lgeom - Lref)[exact | cyl]).max() < 1e-9


def _class_table(cls, diffs: dict) -> str:
    rows = []
    for c in ("exact", "cylinder-iterated", "ellipsoid", "two"):
        mk = cls == c
        if mk.any():
            rows.append(f"  {c:18s} ({mk.sum():4d} pairs) " + "; ".join(
                f"{name}: median {np.median(np.abs(d[mk])) * 1e3:.1e} worst {np.abs(d[mk]).max() * 1e3:.3g} mm"
                for name, d in diffs.items()))
    return "\n".join(rows)


@pytest.mark.slow
@pytest.mark.opensim
def test_moment_arms_match_opensim(seth_geometry):
    g = seth_geometry
    names = [m.name for m in g["model"].muscles]
    cls = _classes(g)
    exact = cls == "exact"
    MA, fd = g["ours"]["MA"], g["ref"]["moment_arm_fd"]
    # OpenSim's computeMomentArm without the AC constraint, compared in OpenSim's generalised
    # speeds and with the moving-point term OpenSim leaves out (module docstring, items 2 and 3)
    st = [SHOULDER.index(c) for c in ("scapula_abduction", "scapula_elevation", "scapula_upward_rot")]
    like_os = MA.copy()
    like_os[:, :, st] = g["ours"]["MA_u"]
    like_os += g["ours"]["same"]
    cm = g["ref_noac"]["moment_arm"]
    print("\nmoment arms -dL/dq, ours - OpenSim central differences (h = 1e-6), worst over 9 coordinates:\n"
          + _per_muscle(names, MA - fd, cls))
    print("moment arms in OpenSim's speeds with the moving-point term - computeMomentArm (AC not enforced):\n"
          + _per_muscle(names, like_os - cm, cls))
    print("per (posture, muscle) class, all 9 coordinates:\n" + _class_table(cls, {
        "vs central differences": MA - fd,
        "vs computeMomentArm (no AC)": like_os - cm,
        "plain -dL/dq vs computeMomentArm (AC)": MA - g["ref"]["moment_arm"]}))
    d_fd = np.abs(MA - fd).max(axis=2)
    d_cm = np.abs(like_os - cm).max(axis=2)
    raw = np.abs(MA - cm).max(axis=2)
    print(f"where lengths are exact: vs central differences {d_fd[exact].max():.2e} m, vs computeMomentArm "
          f"{d_cm[exact].max():.2e} m (plain -dL/dq against it: {raw[exact].max() * 1e3:.1f} mm)")
    # central differences of OpenSim's lengths: rounding of ~1e-16 m lengths over 2e-6 steps
    assert d_fd[exact].max() < 1e-7
    assert d_cm[exact].max() < TIGHT
    # the AC constraint's coupling, what computeMomentArm of the full model adds (reported)
    ac = np.abs(g["ref"]["moment_arm"] - cm)
    print("computeMomentArm with AC enforced - without, worst per coordinate (mm): "
          + ", ".join(f"{c} {ac[:, :, i].max() * 1e3:.1f}" for i, c in enumerate(SHOULDER)))
    gh = [SHOULDER.index(c) for c in ("plane_elv", "shoulder_elv", "axial_rot")]
    assert ac[:, :, gh].max() < TIGHT  # the constraint couples only the girdle's coordinates
    assert ac.max() > 0.01             # ... and there it matters
