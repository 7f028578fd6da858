"""Marker inverse kinematics of an OpenSim model (musclefit.ik_osim) on the Seth 2019 model.

Fast (interpreted solver, no compile): round trips on synthetic markers of known postures
(noise-free: the coordinates to 1e-6 deg; 2 mm noise), gaps, all-NaN frames, a frame that
cannot be fitted, bad input (missing markers named, metres in a file that says mm), the IK
setup reader, a clamped coordinate, the .mot writer, and the parity with OpenSim's own IK of
ABD01, ABD21, FLX01, FLX21 (the shipped .mot: no OpenSim needed). Slow: the compiled solver.
The numbers are printed (``pytest -s``) as well as asserted.
"""
from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from musclefit.errors import MotionDataError, ProblemError
from musclefit.ik_osim import (
    OsimIKSolver,
    belli2023_setup,
    osim_inverse_kinematics,
    read_ik_setup,
    read_osim_markers,
)
from musclefit.motion import read_motion
from musclefit.motion.trc import write_trc
from musclefit.osim import read_osim
from musclefit.sources import SETH_IK, SETH_MARKERS, SETH_OSIM

FILE_MARKERS = ("gu", "centelbow", "EpL", "centpxt8", "centijc7", "ij", "ts", "aa", "ai")
HELD = ("elbow_flexion", "pro_sup")  # no marker on the ulna, radius or hand


@pytest.fixture(scope="module")
def seth():
    return read_osim(SETH_OSIM)


@pytest.fixture(scope="module")
def solver(seth):
    return OsimIKSolver(seth, FILE_MARKERS)


def opensim_q(trial, names):
    mot = read_motion(SETH_IK / f"{trial}.mot", model=str(SETH_OSIM))
    return np.stack([np.asarray(mot.coordinates[c], float) for c in names], axis=1)


def scaled(names, d):
    tr = np.array([c.startswith("ground_thorax_t") for c in names])
    return np.where(tr, d * 1e3, np.degrees(d))  # mm, deg


@pytest.fixture(scope="module")
def truth(solver):
    """A smooth motion (cubic spline, 150 frames) from the default posture through 3 random
    postures inside the box the shipped trials span, on the AC constraint; its markers."""
    from scipy.interpolate import CubicSpline

    box = np.vstack([opensim_q(t, solver.coordinate_names) for t in ("ABD01", "FLX01", "SHRUG01")])
    lo, hi = box.min(axis=0), box.max(axis=0)
    rng = np.random.default_rng(7)
    q0 = solver.kin.default_q()
    keys = np.array([q0] + [lo + rng.random(len(q0)) * (hi - lo) for _ in range(3)])
    keys[:, list(solver.held)] = q0[list(solver.held)]
    Q = CubicSpline(np.arange(4), keys, axis=0)(np.linspace(0, 3, 150))
    Q = solver.project_constraints(Q)
    X = solver.marker_positions(Q)
    return Q, {k: X[:, i] for i, k in enumerate(FILE_MARKERS)}


# --------------------------------------------------------------------------- round trips
def test_round_trip_noise_free(seth, truth):
    Q, mk = truth
    ik = osim_inverse_kinematics(seth, mk, compiled=False)
    d = np.abs(scaled(ik.coordinate_names, ik.q - Q))
    print(f"\nnoise-free round trip, 150 frames: max |dq| {d.max():.2e} deg/mm; marker RMS max "
          f"{np.nanmax(ik.rms):.1e} m; iterations median {np.median(ik.iterations):.0f}")
    assert ik.held == HELD
    assert d.max() < 1e-6  # deg (rotations) and mm (translations)
    assert np.nanmax(ik.rms) < 1e-9 and np.nanmax(ik.constraint_error) < 1e-12
    assert not ik.flagged.any() and ik.converged.all()
    assert ik.q.shape == (150, 17) and ik.marker_errors.shape == (150, 9)


def test_round_trip_noise(seth, truth):
    Q, mk = truth
    rng = np.random.default_rng(3)
    noisy = {k: v + rng.normal(0.0, 0.002, v.shape) for k, v in mk.items()}
    ik = osim_inverse_kinematics(seth, noisy, compiled=False)
    d = scaled(ik.coordinate_names, ik.q - Q)
    rms = dict(zip(ik.coordinate_names, np.sqrt((d ** 2).mean(axis=0))))
    print("\n2 mm noise: coordinate RMS error (deg, mm): " + ", ".join(f"{k} {v:.2f}" for k, v in rms.items()))
    # the humerus's axial rotation is decided by EpL and centelbow, 33 mm apart: the weakest coordinate
    assert rms["axial_rot"] < 8.0
    assert max(v for k, v in rms.items() if k != "axial_rot") < 3.0
    assert 1.5e-3 < np.median(ik.rms) < 4e-3  # 2 mm per axis, 27 residuals less 13 coordinates
    assert ik.converged.all()


def test_gaps_are_zero_weights_not_dropped_frames(seth, truth):
    Q, mk = truth
    gappy = {k: v.copy() for k, v in mk.items()}
    gappy["ai"][40:50] = np.nan   # one scapula marker gone: still decided by ts, aa and the AC constraint
    gappy["EpL"][60] = np.nan  # the humerus keeps gu and centelbow: still decided (gu is 16 mm off the GH centre)
    gappy["EpL"][61] = gappy["centelbow"][61] = np.nan  # gu alone: its rotation about the line GH-gu is free
    ik = osim_inverse_kinematics(seth, gappy, compiled=False)
    assert ik.n_frames == 150
    assert (ik.weights[40:50, ik.markers.index("ai")] == 0).all()
    assert np.isnan(ik.marker_errors[40:50, ik.markers.index("ai")]).all()
    d = np.abs(scaled(ik.coordinate_names, ik.q - Q))
    print(f"\ngaps: max |dq| {d[:61].max():.1e}; frame 61: {ik.status[61]!r} ({ik.note[61]})")
    assert d[:61].max() < 1e-6 and d[62:].max() < 1e-6
    assert (ik.status[40:61] == "ok").all()
    # gu alone on the humerus: flagged, the free rotation kept from the previous frame
    assert ik.status[61] == "underdetermined" and "centelbow, EpL" in ik.note[61] and "axial_rot" in ik.note[61]
    assert np.abs(scaled(ik.coordinate_names, ik.q[61] - ik.q[60])).max() < 5.0
    assert (ik.status != "ok").sum() == 1


def test_all_nan_frame_flagged_not_dropped(seth, truth):
    Q, mk = truth
    gappy = {k: v.copy() for k, v in mk.items()}
    for v in gappy.values():
        v[30] = np.nan
        v[0] = np.nan
    ik = osim_inverse_kinematics(seth, gappy, compiled=False)
    assert ik.n_frames == 150
    assert ik.status[30] == "no markers" and ik.flagged[30] and np.isnan(ik.rms[30])
    assert np.array_equal(ik.q[30], ik.q[29])          # the previous frame's coordinates
    assert ik.status[0] == "no markers" and np.array_equal(ik.q[0], ik.q[1])  # before the first: the next's
    assert np.abs(scaled(ik.coordinate_names, ik.q[31:] - Q[31:])).max() < 1e-6
    assert ik.flagged.sum() == 2


def test_a_frame_that_cannot_be_fitted_is_flagged_with_its_residual(seth, truth):
    _Q, mk = truth
    bad = {k: v.copy() for k, v in mk.items()}
    bad["ts"][77] += np.array([0.0, 0.12, 0.0])  # a swapped or mislabelled marker: 12 cm off
    ik = osim_inverse_kinematics(seth, bad, compiled=False)
    print(f"\nframe 77: {ik.status[77]}: {ik.note[77]}")
    assert ik.flagged[77] and ik.status[77] == "max"
    assert "ts" in ik.note[77] and f"{ik.max[77] * 1e3:.1f} mm" in ik.note[77]
    assert ik.max_marker[77] == "ts" and ik.rms[77] > ik.threshold_m
    assert ik.flagged.sum() == 1
    with pytest.raises(MotionDataError, match="flagged 1 of 150 frames"):
        ik.check()


# --------------------------------------------------------------------------- bad input
def _write(tmp_path, name, mk, units="mm", scale=1.0):
    n = len(next(iter(mk.values())))
    return write_trc(tmp_path / name, np.arange(n) / 100.0, {k: v * scale for k, v in mk.items()}, units=units)


def test_file_lacking_needed_markers_names_them(seth, truth, tmp_path):
    Q, mk = truth
    # gu alone on the humerus: its rotation about the line through the GH centre and gu is free
    path = _write(tmp_path, "no_elbow.trc", {k: v for k, v in mk.items() if k not in ("EpL", "centelbow")})
    with pytest.raises(MotionDataError) as e:
        osim_inverse_kinematics(seth, path, compiled=False)
    msg = str(e.value)
    print("\n" + msg)
    assert "no_elbow.trc" in msg and "leave plane_elv, shoulder_elv, axial_rot undetermined" in msg
    lacks = msg.split("would decide them:")[1].split(".")[0]
    assert "EpL" in lacks and "centelbow" in lacks and "EpM" in lacks  # the model's other humerus markers too
    assert "ts" not in [x.strip() for x in lacks.split(",")]
    # no thorax marker: the thorax (and what hangs from it) is free in ground
    path = _write(tmp_path, "no_thorax.trc", {k: v for k, v in mk.items() if k not in ("ij", "centijc7", "centpxt8")})
    with pytest.raises(MotionDataError) as e:
        osim_inverse_kinematics(seth, path, compiled=False)
    lacks = [x.strip() for x in str(e.value).split("would decide them:")[1].split(".")[0].split(",")]
    assert "ground_thorax_rot_x" in str(e.value) and {"ij", "c7", "px", "t8", "centijc7"} <= set(lacks)
    # a scapula without its markers is still decided (by the humerus, the AC constraint and the
    # ellipsoid joint): no error, and the noise-free fit is exact
    ik = osim_inverse_kinematics(seth, {k: v[:20] for k, v in mk.items() if k not in ("ts", "ai")}, compiled=False)
    assert np.abs(scaled(ik.coordinate_names, ik.q - Q[:20])).max() < 1e-5


def test_no_shared_marker(seth, truth, tmp_path):
    _Q, mk = truth
    path = _write(tmp_path, "renamed.trc", {f"X{k}": v for k, v in mk.items()})
    with pytest.raises(MotionDataError, match="none of the file's markers"):
        osim_inverse_kinematics(seth, path, compiled=False)
    ik = osim_inverse_kinematics(seth, path, compiled=False, marker_map={f"X{k}": k for k in mk})
    assert ik.markers == FILE_MARKERS and not ik.flagged.any()


def test_units_m_instead_of_mm_detected(seth, truth, tmp_path):
    _Q, mk = truth
    path = _write(tmp_path, "metres.trc", mk, units="mm", scale=1e-3)  # numbers in m, header mm
    with pytest.raises(MotionDataError) as e:
        read_osim_markers(seth, path)
    msg = str(e.value)
    print("\n" + msg)
    assert "metres.trc" in msg and "line 3" in msg and "suggest m:" in msg
    path = _write(tmp_path, "mm_said_m.trc", {k: v * 1e3 for k, v in mk.items()}, units="m")  # numbers in mm
    with pytest.raises(MotionDataError, match="suggest mm"):
        osim_inverse_kinematics(seth, path, compiled=False)
    good = _write(tmp_path, "good.trc", mk)
    assert read_osim_markers(seth, good).units == "mm"


def test_bad_options(seth, truth):
    _Q, mk = truth
    with pytest.raises(ProblemError, match="do not share"):
        osim_inverse_kinematics(seth, mk, weights={"acc": 1.0}, compiled=False)
    with pytest.raises(ProblemError, match="finite and >= 0"):
        osim_inverse_kinematics(seth, mk, weights={"ts": -1.0}, compiled=False)
    with pytest.raises(ProblemError, match="no such coordinate"):
        osim_inverse_kinematics(seth, mk, coordinate_tasks={"nope": (1.0, None)}, compiled=False)
    with pytest.raises(ProblemError, match="every marker has weight 0"):
        osim_inverse_kinematics(seth, mk, weights={k: 0.0 for k in mk}, compiled=False)


# --------------------------------------------------------------------------- setup, weights, tasks
SETUP_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
  <InverseKinematicsTool>
    <IKTaskSet><objects>
      <IKMarkerTask name="ij"><apply>true</apply><weight>1</weight></IKMarkerTask>
      <IKMarkerTask name="ai"><apply>true</apply><weight>0.5</weight></IKMarkerTask>
      <IKMarkerTask name="ts"><apply>false</apply><weight>3</weight></IKMarkerTask>
      <IKCoordinateTask name="scapula_winging"><apply>true</apply><weight>0.0001</weight>
        <value_type>manual_value</value_type><value>0.25</value></IKCoordinateTask>
      <IKCoordinateTask name="scapula_abduction"><apply>true</apply><weight>0</weight>
        <value_type>manual_value</value_type><value>0</value></IKCoordinateTask>
      <IKCoordinateTask name="clav_prot"><apply>true</apply><weight>2e-4</weight>
        <value_type>default_value</value_type></IKCoordinateTask>
    </objects></IKTaskSet>
    <marker_file>Unassigned</marker_file>
  </InverseKinematicsTool>
</OpenSimDocument>
"""


def test_read_ik_setup(tmp_path):
    p = tmp_path / "setup.xml"
    p.write_text(SETUP_XML)
    s = read_ik_setup(p)
    assert s.marker_weights == {"ij": 1.0, "ai": 0.5}  # ts not applied: not tracked (OpenSim 4)
    assert s.coordinate_tasks == {"scapula_winging": (1e-4, 0.25), "clav_prot": (2e-4, None)}  # weight 0: none
    assert math.isinf(s.constraint_weight)
    p.write_text(SETUP_XML.replace("manual_value</value_type><value>0.25", "from_file</value_type><value>0.25"))
    with pytest.raises(ProblemError, match="from a file"):
        read_ik_setup(p)
    p.write_text(SETUP_XML.replace("<marker_file>", "<constraint_weight>20</constraint_weight><marker_file>"))
    with pytest.raises(ProblemError, match="constraint_weight 20"):
        read_ik_setup(p)
    b = belli2023_setup()
    assert set(b.marker_weights) == set(FILE_MARKERS)
    assert {k for k, v in b.marker_weights.items() if v == 0.5} == {"ts", "aa", "ai"}
    assert b.coordinate_tasks["scapula_upward_rot"] == (2e-4, None)


def test_setup_weights_and_tasks_are_opensims_objective(seth, truth):
    """F = sum(w e^2) / (2 sum w) + sum(c (q - v)^2) / 2, as Simbody's Markers and QValue goals."""
    _Q, mk = truth
    setup = belli2023_setup()
    ik = osim_inverse_kinematics(seth, {k: v[:20] for k, v in mk.items()}, setup=setup, compiled=False)
    w = np.array([setup.marker_weights[k] for k in ik.markers])
    e2 = ik.marker_errors ** 2
    F = (e2 * w).sum(axis=1) / (2 * w.sum())
    for c, (cw, _v) in setup.coordinate_tasks.items():
        j = ik.coordinate_names.index(c)
        F += cw * (ik.q[:, j] - seth.coordinates()[c].default) ** 2 / 2
    assert np.allclose(F, ik.objective, rtol=1e-12, atol=0)
    ev = ik.evaluate(ik.q)
    assert ev["projected_gradient"].max() < 1e-12
    # the tasks pull the scapula towards its default posture: noise-free markers are no longer met exactly
    assert np.nanmax(ik.rms) > 1e-4


def test_clamped_coordinate_is_bounded(seth, truth):
    """Only clamped coordinates are bounded (OpenSim's AssemblySolver::restrictQ); the solution
    then sits on the bound with the gradient pushing outwards."""
    Q, mk = truth
    j = list(seth.coordinates()).index("scapula_upward_rot")
    frames = slice(100, 104)
    hi = float(Q[frames, j].min()) - 0.05  # below the true value in each of these frames
    joints = []
    for jt in seth.joints:
        cs = tuple(dataclasses.replace(c, clamped=True, range=(-1.0, hi)) if c.name == "scapula_upward_rot" else c
                   for c in jt.coordinates)
        joints.append(dataclasses.replace(jt, coordinates=cs))
    clamped = dataclasses.replace(seth, joints=tuple(joints))
    ik = osim_inverse_kinematics(clamped, {k: v[frames] for k, v in mk.items()}, compiled=False)
    free = osim_inverse_kinematics(seth, {k: v[frames] for k, v in mk.items()}, compiled=False)
    print(f"\nclamped at {np.degrees(hi):.2f} deg: {np.degrees(ik.q[:, j])}; status {list(ik.status)}")
    assert np.allclose(ik.q[:, j], hi, atol=1e-12)
    assert ik.converged.all() and "scapula_upward_rot" not in ik.out_of_range
    assert (ik.objective > free.objective).all()
    assert ik.constraint_error.max() < 1e-10


def test_table_and_mot(seth, truth, tmp_path):
    _Q, mk = truth
    ik = osim_inverse_kinematics(seth, {k: v[:10] for k, v in mk.items()}, compiled=False)
    t = ik.table()
    assert list(t.columns[:18]) == ["time", *ik.coordinate_names]
    for c in ("ik.total_squared_error", "ik.rms", "ik.max", "ik.max_marker", "ik.flagged", "ik.status", "ik.constraint", "ik.error.ai"):
        assert c in t.columns
    p = ik.write_mot(tmp_path / "out.mot")
    back = read_motion(p, model=str(SETH_OSIM))
    q = np.stack([np.asarray(back.coordinates[c]) for c in ik.coordinate_names], axis=1)
    assert np.abs(q - ik.q).max() < 1e-8  # 8 decimals (deg, m)
    assert "frames/s" in ik.summary()


# --------------------------------------------------------------------------- OpenSim parity
def parity(trial, compiled=False):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ABD21, FLX21: NumFrames one short in the header
        ik = osim_inverse_kinematics(SETH_OSIM, SETH_MARKERS / f"{trial}.trc", setup=belli2023_setup(),
                                     compiled=compiled)
    q_os = opensim_q(trial, ik.coordinate_names)
    assert q_os.shape == ik.q.shape
    ev = ik.evaluate(q_os)
    d = scaled(ik.coordinate_names, ik.q - q_os)
    rms = dict(zip(ik.coordinate_names, np.sqrt((d ** 2).mean(axis=0))))
    rel = (ev["objective"] - ik.objective) / ik.objective
    # OpenSim leaves the AC constraint open by up to its tolerance (1e-6 m), which can lower its
    # objective by ~1e-6 (relative) in a few frames; put on the constraint it is never below ours
    rel_on = (ik.evaluate(ik.solver.project_constraints(q_os))["objective"] - ik.objective) / ik.objective
    print(f"\n{trial}: ours - OpenSim, RMS (deg, mm): " + ", ".join(f"{k} {v:.3f}" for k, v in rms.items()))
    print(f"{trial}: marker RMS median ours {np.median(ik.rms) * 1e3:.3f} mm, OpenSim {np.median(ev['rms']) * 1e3:.3f} "
          f"mm; OpenSim's objective higher by a median {np.median(rel):.1e} (min {rel.min():.1e}, on the "
          f"constraint {rel_on.min():.1e}); OpenSim's "
          f"projected gradient max {ev['projected_gradient'].max():.2e}; AC gap ours {ik.constraint_error.max():.0e}, "
          f"OpenSim {ev['constraint'].max():.1e} m")
    # the same objective, solved to convergence: close to OpenSim, and never worse
    assert max(rms[c] for c in ik.coordinate_names if c not in ("plane_elv", "axial_rot")) < 0.4
    assert rms["plane_elv"] < 1.0 and rms["axial_rot"] < 2.0
    assert rel_on.min() > -1e-9 and rel.min() > -1e-4
    assert abs(np.median(ik.rms) - np.median(ev["rms"])) < 1e-4
    # OpenSim stopped where IPOPT's dual infeasibility tolerance (the IK tool's accuracy, 1e-5) was met
    assert ev["projected_gradient"].max() < 1.01e-5 and ev["projected_gradient"].min() > 1e-9
    assert ik.evaluate(ik.q)["projected_gradient"].max() < 1e-12
    assert ik.constraint_error.max() < 1e-12 and ev["constraint"].max() < 1.1e-6
    assert ik.held == HELD and np.abs(ik.q[:, -2:] - q_os[:, -2:]).max() < 1e-5  # the .mot: 34.320 deg
    assert not ik.flagged.any()
    return ik, q_os


def test_parity_with_opensim_abd01():
    parity("ABD01")


@pytest.mark.parametrize("trial", ["ABD21", "FLX01", "FLX21"])
def test_parity_with_opensim_other_trials(trial):
    parity(trial)


@pytest.mark.slow
def test_compiled_equals_interpreted(tmp_path, monkeypatch):
    """The frame solver compiled to C (here into a fresh cache folder: a compile of ~10 s)."""
    from musclefit import ik_osim

    monkeypatch.setenv("MUSCLEFIT_CACHE", str(tmp_path))
    monkeypatch.setattr(ik_osim, "_SOLVERS", {})
    ik_c, _ = parity("ABD01", compiled=True)
    assert ik_c.solver.compiled_library is not None and tmp_path in ik_c.solver.compiled_library.parents
    ik_i, _ = parity("ABD01", compiled=False)
    assert ik_c.compiled and not ik_i.compiled
    assert np.abs(ik_c.q - ik_i.q).max() < 1e-9
    print(f"\ncompiled {ik_c.frames_per_second:.0f} frames/s, interpreted {ik_i.frames_per_second:.0f} frames/s")


def test_command(seth, truth, tmp_path, capsys):
    """``musclefit ik-osim`` (the subcommand this module adds with add_parser)."""
    import argparse

    from musclefit.ik_osim import add_parser

    _Q, mk = truth
    trc = _write(tmp_path, "cmd.trc", {k: v[:30] for k, v in mk.items()})
    ap = argparse.ArgumentParser()
    add_parser(ap.add_subparsers(dest="command"))
    args = ap.parse_args(["ik-osim", str(trc), "--setup", "belli2023", "--weight", "ai=0.25", "--interpreted",
                          "-o", str(tmp_path / "out.mot"), "--table", str(tmp_path / "out.csv"), "--strict"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "inverse kinematics: 30 frames" in out and "out.mot" in out
    import pandas as pd

    t = pd.read_csv(tmp_path / "out.csv")
    assert len(t) == 30 and "ik.error.ts" in t.columns
    args = ap.parse_args(["ik-osim", str(trc), "--weight", "ai"])
    with pytest.raises(ProblemError, match="MARKER=WEIGHT"):
        args.func(args)
