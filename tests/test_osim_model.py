"""A second model: the Seth 2019 shoulder read from its .osim file and solved by the same statics.

Physics checked by physics: the solved muscle forces must balance gravity along every
motion the model allows (virtual work with the moment arms -dL/dq and the centres of mass,
which never see the equilibrium matrix nor the reaction basis), and the equations must hold.
"""
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from musclefit.errors import ModelFileError, MotionDataError, ProblemError

ROOT = Path(__file__).resolve().parents[1]
SETH = ROOT / "datasets" / "sources" / "seth2019" / "models" / "seth2019_TSM_subject_noWeight.osim"
IK = ROOT / "datasets" / "sources" / "seth2019" / "ik"


@pytest.fixture(scope="module")
def seth():
    from musclefit.model.osim_shoulder import load_osim_model

    return load_osim_model(SETH)


@pytest.fixture(scope="module")
def abd(seth):
    from musclefit.motion import read_motion
    from musclefit.pipeline import solve_motion

    motion = read_motion(IK / "ABD01.mot")[::40]
    return motion, solve_motion(seth, motion, hand_load_kg=0.0, gh_constraint=False)


def test_topology_comes_from_the_joints_and_the_constraint(seth):
    top = seth.topology
    kinds = {r.name: (r.kind, r.parent, r.child, len(r.unknowns)) for r in top.reactions}
    # SC turns about two axes: three forces and the moment about the third axis;
    # the ScapulothoracicJoint allows 4 of 6 motions: 2 wrench components; AC is the point constraint
    assert kinds == {"sc": ("constraint", "thorax", "clavicle", 4), "st": ("constraint", "thorax", "scapula", 2),
                     "ac": ("ball", "clavicle", "scapula", 3), "gh": ("ball", "scapula", "humerus", 3)}
    assert top.n_eq == 18 and [s.reference for s in top.segments] == ["sc", "ac", "gh"]
    assert seth.input_names[-2:] == ("elbow_flexion", "pro_sup") and len(seth.coordinate_names) == 9
    assert seth.n_elements == 33


def test_every_frame_solves_with_residuals_at_rounding(abd):
    _, res = abd
    t = res.table
    assert (t["status"] == "optimal").all()
    assert t["residual.force"].max() < 1e-9 and t["residual.moment"].max() < 1e-9
    assert {"sc.moment1", "st.1", "st.2", "ac.x", "gh.z"} <= set(t.columns)


def _moment_arm_functions(model):
    """q -> (r_W, r, dcom/dq, dgap/dq): the moment arms of the lines of action (the unit-tension
    wrench W of each element on the segments' twists per coordinate, by finite kinematics,
    not the statics), -dL/dq, the centres of mass' and the AC gap's Jacobians."""
    kin = model.kinematics
    nq = len(model.coordinate_names)
    q = ca.SX.sym("q", len(model.input_names))
    qd = kin.default_q()[len(model.input_names):]
    geo = model.functions["geometry"](q=q)
    poses = kin.poses(ca.vertcat(q, ca.DM(qd)))
    Rt, pt = poses[model.body_map["thorax"]]
    T = []
    for s, b in enumerate(("clavicle", "scapula", "humerus")):
        R = ca.mtimes(Rt.T, poses[model.body_map[b]][0])
        ref = geo["origins"][:, s]
        cols = []
        for j in range(nq):
            Om = ca.mtimes(ca.reshape(ca.jacobian(ca.vec(R), q[j]), 3, 3), R.T)
            cols.append(ca.vertcat(ca.jacobian(ref, q[j]), Om[2, 1], Om[0, 2], Om[1, 0]))
        T.append(ca.horzcat(*cols))
    gap = ca.vertcat(*kin.point_constraint_errors(poses).values())
    return ca.Function("f", [q], [ca.mtimes(geo["W"].T, ca.vertcat(*T)), -ca.jacobian(geo["L"], q)[:, :nq],
                                  ca.jacobian(ca.vec(geo["com"]), q)[:, :nq],
                                  ca.jacobian(ca.mtimes(Rt.T, gap), q)[:, :nq]])


def _ellipsoid_wrapped(model):
    """Elements whose wrapped path is not an exact shortest path: an ellipsoid wrap, or two
    wrap objects on one path (solved by alternating passes)."""
    osim_wraps = model.kinematics.model.wrap_objects
    return np.array([len(m.wraps) > 1 or any(osim_wraps[w].type == "ellipsoid" for w, _ in m.wraps)
                     for m in model.muscles])


def test_lines_of_action_are_the_length_gradient(seth, abd):
    """W's power on the bones' twists equals -dL/dq: exactly (1e-9 m) for straight paths and
    paths over one sphere or cylinder; within 3 mm for ellipsoid wraps (musclefit's shortest
    planar section is an accurate, not exact, geodesic; DAS4: 0.5 mm) and paths over two
    wrap objects. Moving path points: next test."""
    motion, _ = abd
    f = _moment_arm_functions(seth)
    ell = _ellipsoid_wrapped(seth)
    frames = seth.frames_from_motion(motion, 0.0)
    exact = inexact = 0.0
    for i in range(frames.n):
        rW, r, _, _ = (np.array(x) for x in f(frames.coordinates[i]))
        d = np.abs(rW - r).max(axis=1)
        exact, inexact = max(exact, d[~ell].max()), max(inexact, d[ell].max())
    assert exact < 1e-9 and inexact < 3e-3, (exact, inexact)


def test_moving_path_points_do_their_work_on_their_coordinates(tmp_path):
    """The latissimus dorsi's moving points, without its ellipsoid wrap: exact."""
    import re

    from musclefit.model.osim_shoulder import load_osim_model

    text = SETH.read_text()
    start = text.index('<Millard2012EquilibriumMuscle name="LatissimusDorsi_S">')
    end = text.index("</Millard2012EquilibriumMuscle>", start)
    block = re.sub(r"<PathWrap name=.*?</PathWrap>", "", text[start:end], flags=re.S)
    p = tmp_path / "no_wrap.osim"
    p.write_text(text[:start] + block + text[end:])
    m = load_osim_model(p)
    k = m.element_names.index("LatissimusDorsi_S")
    assert not m.muscles[k].wraps
    f = _moment_arm_functions(m)
    rng = np.random.default_rng(5)
    lo, hi = m.coordinate_ranges().T
    for _ in range(5):
        q = np.r_[lo + (hi - lo) * rng.random(len(lo)), 1.0, 0.5]
        rW, r, _, _ = (np.array(x) for x in f(q))
        assert np.abs(rW[k] - r[k]).max() < 1e-9
        assert np.abs(r[k]).max() > 1e-3


def test_forces_balance_gravity_along_every_allowed_motion(seth, abd):
    """sum_m r_mj F_m + Q_j = 0 on every virtual motion dq that keeps the AC points together
    (Q_j = sum_b m_b g . dc_b/dq_j): the reactions do no work on those. r = -dL/dq, and for the
    ellipsoid-wrapped elements their lines of action (see above). Neither the equilibrium
    matrix nor the reaction basis enters."""
    motion, res = abd
    nq = len(seth.coordinate_names)
    f = _moment_arm_functions(seth)
    ell = _ellipsoid_wrapped(seth)
    sp = seth.spec
    masses = [sp.bones["clavicle"].mass, sp.bones["scapula"].mass, sp.bones["humerus"].mass,
              sum(sp.bones[b].mass for b in ("ulna", "radius", "hand"))]
    frames = seth.frames_from_motion(motion, 0.0)
    F = res.table[[f"force.{e}" for e in seth.element_names]].to_numpy()
    worst = 0.0
    for i in range(frames.n):
        rW, r, dc, C = (np.array(x) for x in f(frames.coordinates[i]))
        r[ell] = rW[ell]
        dc = dc.reshape(3, 4, nq, order="F")  # d(com[:, b])/dq
        Q = sum(masses[b] * frames.gravity[i] @ dc[:, b, :] for b in range(4))
        tau = r.T @ F[i] + Q
        _, s, Vt = np.linalg.svd(C)
        N = Vt[np.sum(s > 1e-9):].T  # motions that keep the AC points together
        assert N.shape[1] == nq - 3
        worst = max(worst, np.abs(N.T @ tau).max() / (np.abs(r.T @ F[i]).max() + np.abs(Q).max()))
    assert worst < 1e-9, worst


def test_glenoid_default_is_built_from_the_scapula_markers(seth):
    sp = seth.spec
    assert abs(np.linalg.norm(sp.glenoid_normal) - 1) < 1e-12 and abs(sp.glenoid_normal @ sp.glenoid_superior) < 1e-12


def _edited(tmp_path, old, new, count=1):
    text = SETH.read_text()
    assert old in text
    p = tmp_path / "edited.osim"
    p.write_text(text.replace(old, new, count))
    return p


def test_a_model_without_glenoid_markers_says_what_to_give(tmp_path):
    from musclefit.model.osim_shoulder import load_osim_model

    p = _edited(tmp_path, '<Marker name="aa">', '<Marker name="acromial_angle">')
    with pytest.raises(ModelFileError, match=r"no glenoid.*no marker AA.*glenoid="):
        load_osim_model(p)
    m = load_osim_model(p, glenoid={"normal": [0, 0, 1], "superior": [0, 1, 0]})
    assert np.allclose(m.spec.glenoid_normal, [0, 0, 1])


def test_a_muscle_point_on_a_body_that_does_not_exist_is_named(tmp_path):
    from musclefit.model.osim_shoulder import load_osim_model

    old = ('<PathPoint name="TrapeziusScapula5-P1">\n'
           '\t\t\t\t\t\t\t\t\t<!--Path to a Component that satisfies the Socket \'parent_frame\' of type '
           'PhysicalFrame (description: The frame in which this path point is defined.).-->\n'
           '\t\t\t\t\t\t\t\t\t<socket_parent_frame>/bodyset/thorax</socket_parent_frame>')
    p = _edited(tmp_path, old, old.replace("/bodyset/thorax", "/bodyset/pelvis"))
    with pytest.raises(ModelFileError, match=r"pelvis"):
        load_osim_model(p)


def test_a_coupler_constraint_is_refused_by_name(tmp_path):
    from musclefit.model.osim_shoulder import load_osim_model
    from musclefit.osim import read_osim

    osim = read_osim(SETH)
    from dataclasses import replace

    from musclefit.osim import Constraint
    bad = replace(osim, constraints=osim.constraints + (Constraint("rhythm", "CoordinateCouplerConstraint", {}),))
    import musclefit.osim as mo

    orig = mo.read_osim
    try:
        mo.read_osim = lambda path: bad
        with pytest.raises(ModelFileError, match="'rhythm'.*CoordinateCouplerConstraint"):
            load_osim_model(SETH)
    finally:
        mo.read_osim = orig


def test_a_motion_of_another_model_is_refused_with_what_to_give(seth):
    from musclefit.motion import read_motion
    from musclefit.pipeline import solve_motion

    motion = read_motion(ROOT / "datasets" / "motion" / "seth2019" / "ABD01.csv")[:3]
    with pytest.raises(MotionDataError, match="inverse-kinematics .mot of this model"):
        solve_motion(seth, motion)
    ik = read_motion(IK / "ABD01.mot")[:5]
    with pytest.raises(ProblemError, match="dynamic mode"):
        solve_motion(seth, ik, mode="dynamic")
