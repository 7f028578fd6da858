"""Marker placement (OpenSim's MarkerPlacer) and IK on placed markers, the default for .trc files.

First synthetic markers with known offsets from the bony landmarks (round trips with known
answers), then the model file's ``[markers]``, then the shipped Seth 2019 trials.
"""
from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

from musclefit import ik
from musclefit.errors import ModelFileError, MotionDataError, ProblemError
from musclefit.sources import SETH_MARKERS

ABD01_TRC = SETH_MARKERS / "ABD01.trc"
SETH_SET = ("AA", "TS", "AI", "GH", "EL", "ELEM")
#: skin-marker offsets from the bony landmarks in their bones' frames (m): of the size the
#: Seth 2019 trials show (20-60 mm), in every direction
OFFSETS = {"AA": (0.012, 0.018, -0.025), "TS": (-0.01, 0.02, 0.03), "AI": (0.02, -0.015, 0.028),
           "GH": (0.0, 0.022, 0.015), "EL": (0.01, -0.008, 0.012), "ELEM": (-0.006, 0.004, 0.018)}


def angle_deg(A, B):
    c = (np.trace(np.swapaxes(A, -1, -2) @ B, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


@pytest.fixture(scope="module")
def truth(model):
    """ABD01's postures through the rhythm girdle (on the ellipsoid): coordinates (N, 9), rotations."""
    import musclefit
    from musclefit.kinematics import frames_from_motion

    csv = SETH_MARKERS.parents[2] / "motion" / "seth2019" / "ABD01.csv"
    frames, _ = frames_from_motion(model, musclefit.read_motion(csv), girdle="rhythm")
    return ik.coordinates_from_rotations(model, frames.R), frames.R


def skin_markers(model, q, offsets=OFFSETS):
    """Markers at the bony landmarks plus ``offsets`` (bone frame) at coordinates q: the
    subject's marker set (name -> (bone, position)) and the measured positions (N, 3)."""
    ch = ik._chain(model)
    set_ = {}
    for k, n in enumerate(ik.FITTED_LANDMARKS):
        if n in offsets:
            set_[n] = (ch.BONES[ch.point_bone[k]], ch.points[k] + np.asarray(offsets[n]))
    chs = ik._chain(model, set_)
    X = chs.evaluate(chs.joint_rotations(np.atleast_2d(q)), jac=False)["X"]
    meas = {n: X[:, ik.FITTED_LANDMARKS.index(n)].copy() for n in offsets}
    for n, p in ch.thorax.items():
        meas[n] = np.broadcast_to(p, (X.shape[0], 3)).copy()
    return set_, meas


# --------------------------------------------------------------------------- known answers
def test_placement_at_the_known_posture_recovers_the_offsets(model, truth):
    q, _ = truth
    set_, meas = skin_markers(model, q[0])
    pl = ik.place_markers(model, {k: np.repeat(v, 5, axis=0) for k, v in meas.items()}, coordinates=q[0])
    assert set(pl.markers) == set(SETH_SET) and pl.posture == "given"
    for n, (bone, p) in pl.markers.items():
        assert bone == set_[n][0]
        assert np.abs(p - set_[n][1]).max() < 1e-12, n
        assert abs(pl.moved_m[n] - np.linalg.norm(OFFSETS[n])) < 1e-12
    # the bony landmarks at that posture miss the markers by the offsets
    assert pl.rms_before_m == pytest.approx(np.sqrt(np.mean([np.sum(np.square(v)) for v in OFFSETS.values()])), 1e-9)


def test_ik_on_placed_markers_recovers_postures_that_bony_landmarks_miss(model, truth):
    """With the markers placed at a known static posture, IK recovers every posture of the
    abduction (noise-free: to 1e-4 deg); fitting the bony landmarks to the same markers
    misses them by degrees."""
    q, R = truth
    idx = np.arange(0, len(q), 25)
    set_, meas = skin_markers(model, q[idx])
    pl = ik.place_markers(model, {k: v[:1] for k, v in meas.items()}, coordinates=q[idx[0]])
    fit = ik.inverse_kinematics(model, meas, landmark_positions=pl.markers, placement=pl)
    err = angle_deg(fit.rotations[:, 1:], R[idx, 1:])  # scapula, humerus (the clavicle's twist is unmeasured)
    assert err.max() < 1e-4, err.max()
    assert np.nanmax(fit.rms) < 1e-7 and not fit.flagged.any()
    assert np.abs(fit.contact_gaps).max() < 1e-9
    assert fit.placement is pl and "markers placed on" in fit.summary()
    bony = ik.inverse_kinematics(model, meas)
    assert np.median(angle_deg(bony.rotations[:, 1], R[idx, 1])) > 2.0  # the scapula bent to absorb the offsets
    assert np.median(bony.rms) > 0.01


def test_placement_by_ik_moves_nothing_when_markers_are_the_landmarks(model, truth):
    q, _ = truth
    _, meas = skin_markers(model, q[300], offsets={n: (0.0, 0.0, 0.0) for n in SETH_SET})
    pl = ik.place_markers(model, meas)
    assert pl.posture == "inverse kinematics" and pl.rms_before_m < 1e-7
    assert max(pl.moved_m.values()) < 1e-6


def test_placement_by_ik_on_offset_markers_fits_its_static_frame_exactly(model, truth):
    """Without the posture, IK on the bony landmarks gives the static posture (biased by the
    offsets), and the markers placed there meet the static frame exactly."""
    q, _ = truth
    _, meas = skin_markers(model, q[0])
    pl = ik.place_markers(model, meas)
    assert pl.rms_before_m > 0.01
    fit = ik.inverse_kinematics(model, meas, landmark_positions=pl.markers)
    assert fit.rms[0] < 1e-6


def test_elem_is_placed_as_itself(model):
    ch = ik._chain(model, {"ELEM": ("humerus", (0.01, -0.3, 0.02))})
    assert np.allclose(ch.points[ik.FITTED_LANDMARKS.index("ELEM")], (0.01, -0.3, 0.02))
    ch0 = ik._chain(model)
    k = ik.FITTED_LANDMARKS.index
    assert np.allclose(ch0.points[k("ELEM")], 0.5 * (ch0.points[k("EL")] + ch0.points[k("EM")]))


# --------------------------------------------------------------------------- the static window
def _moving(n=100, rate=100.0, still_s=0.3):
    t = np.arange(n) / rate
    base = {n_: np.tile(np.array([0.1 * i, 0.2, 0.3]), (len(t), 1)) for i, n_ in enumerate(SETH_SET)}
    move = np.clip(t - still_s, 0.0, None)[:, None] * np.array([0.2, 0.0, 0.0])  # 0.2 m/s after still_s
    return t, {k: v + move for k, v in base.items()}


def test_static_window_finds_the_opening_still_frames():
    t, P = _moving(still_s=0.3)
    stop = ik.static_window(t, P)
    # the first frame beyond 5 mm of the opening mean: 0.3 s + 0.025 s at 0.2 m/s
    assert 31 <= stop <= 33
    assert ik.static_window(t, P, max_s=0.15) == 16  # capped
    t, P = _moving(still_s=0.0)
    assert ik.static_window(t, P) is None  # moving from the start
    t, P = _moving(still_s=0.3)
    P["TS"][10] = np.nan
    assert ik.static_window(t, P) is None  # a gap inside the first 0.1 s


# --------------------------------------------------------------------------- choosing the markers
def test_choose_placement(model, tmp_path):
    inp = ik.read_landmarks(model, ABD01_TRC)
    pl = ik.choose_placement(model, inp, "auto")
    assert pl is not None and pl.source.startswith("ABD01.trc, opening frames (lines 6-106, 0.00-1.00 s)")
    assert ik.choose_placement(model, inp, "model") is None
    with_markers = replace(model.spec, markers=pl.markers)
    fake = type("M", (), {"spec": with_markers})()
    assert ik.choose_placement(fake, inp, "auto") is None  # the model's placed markers win
    moving = ik.IKInput({k: v[450:] for k, v in inp.positions.items()}, inp.time[450:], inp.rows[450:], inp.source,
                        inp.units, inp.mapping, inp.thorax_rotation[450:])
    with pytest.raises(MotionDataError, match="does not open with a static posture.*--markers FILE"):
        ik.choose_placement(model, moving, "opening")
    with pytest.warns(ik.MarkerPlacementWarning, match="model's own landmarks are fitted"):
        assert ik.choose_placement(model, moving, "auto") is None
    with pytest.raises(MotionDataError, match="no such file"):
        ik.choose_placement(model, inp, tmp_path / "static.trc")
    with pytest.raises(ProblemError, match="marker placement"):
        ik.choose_placement(model, inp, 3)


def test_place_markers_refuses_a_bad_posture(model, truth):
    q, _ = truth
    _, meas = skin_markers(model, q[0])
    with pytest.raises(ProblemError, match="9 finite coordinates"):
        ik.place_markers(model, meas, coordinates=q[0, :8])
    with pytest.raises(MotionDataError, match="the scapula needs three"):
        ik.place_markers(model, {k: v for k, v in meas.items() if k not in ("AA", "TS", "GH")})


# --------------------------------------------------------------------------- the model file
def test_markers_in_the_model_file_round_trip(model, tmp_path):
    from musclefit.model.spec import load_spec, write_spec

    spec = load_spec(model.spec.path)
    assert spec.markers == {}
    mk = {"AA": ("scapula", np.array([0.01, 0.02, 0.03])), "ELEM": ("humerus", np.array([0.0, -0.28, 0.01]))}
    p = tmp_path / "subject.toml"
    write_spec(replace(spec, path=str(p), markers=mk, markers_placed_on="static.trc (static trial, 50 frames)"), p)
    back = load_spec(p)
    assert set(back.markers) == {"AA", "ELEM"} and back.markers_placed_on == "static.trc (static trial, 50 frames)"
    for k in mk:
        assert back.markers[k][0] == mk[k][0] and np.allclose(back.markers[k][1], mk[k][1])
    text = p.read_text()
    for bad, msg in (('[markers.XX]', r"\[markers.XX\]: a marker is one of"),
                     ('[markers.AA]\nbone = "thorax"', "bone = 'thorax' is not one of"),):
        q = tmp_path / "bad.toml"
        if bad.startswith("[markers.XX]"):
            q.write_text(text.replace("[markers.AA]", "[markers.XX]"))
        else:
            q.write_text(text.replace('[markers.AA]\n# the subject\'s marker, placed on a static trial (inverse '
                                      'kinematics fits it)\nbone = "scapula"', bad))
        with pytest.raises(ModelFileError, match=msg):
            load_spec(q)
    q.write_text(text.replace("position_m = [0.01, 0.02, 0.03]", "position_m = [10.0, 20.0, 30.0]"))
    with pytest.raises(ModelFileError, match="more than 1 m"):
        load_spec(q)


def static_trial(folder, frames=50):
    """ABD01's opening ``frames`` frames (the arm at rest) as a static trial file."""
    lines = ABD01_TRC.read_text().splitlines(True)
    h = lines[2].rstrip("\n").split("\t")
    h[2] = h[7] = str(frames)
    static = folder / "static.trc"
    static.write_text("".join(lines[:2] + ["\t".join(h) + "\n"] + lines[3:5 + frames]))
    return static


def test_scaled_model_with_a_static_trial_carries_placed_markers(tmp_path):
    """``musclefit scale --static`` places the markers (written as [markers]); IK on a trial
    with that model fits them and the results say so."""
    import musclefit
    from musclefit import scale

    static = static_trial(tmp_path)
    out = tmp_path / "subject.toml"
    spec, rep = scale.scale_model("das4_shoulder", 70.0, static_trial=static, out=out)
    assert set(spec.markers) == set(SETH_SET) and rep.placement is not None
    assert "markers placed on static.trc (static trial, 50 frames)" in "\n".join(rep.lines())
    m = musclefit.load_model(out)
    assert set(m.spec.markers) == set(SETH_SET)
    inp = ik.read_landmarks(m, static)
    fit = ik.inverse_kinematics(m, inp.positions)  # the model's own markers: its placed ones
    assert np.median(fit.rms) < 1e-3  # the static frames themselves, to the frames' jitter
    spec2, _ = scale.scale_model("das4_shoulder", 70.0, static_trial=static, place_markers=False)
    assert spec2.markers == {}


# --------------------------------------------------------------------------- the shipped trials
def test_default_girdle_for_a_trc_is_ik_on_placed_markers(model, tmp_path):
    """``musclefit solve ABD01.trc``: IK, on markers placed on the trial's opening static
    second; the marker RMS falls from 37 to 14 mm (OpenSim's IK on the Seth 2019 model: 10 mm)."""
    import musclefit

    res = musclefit.solve_motion(model, musclefit.read_motion(ABD01_TRC))
    meta = res.metadata
    assert meta["girdle"] == "ik" and meta["ik"]["markers"] == "placed"
    assert meta["ik"]["placement"]["source"].startswith("ABD01.trc, opening frames")
    assert meta["ik"]["fitted"] == list(SETH_SET)
    rms = res.table["ik.rms"].to_numpy()
    print(f"\nABD01.trc, markers placed on its opening second: marker RMS median {np.median(rms) * 1e3:.1f} mm, "
          f"95 % {np.percentile(rms, 95) * 1e3:.1f}, max {rms.max() * 1e3:.1f}; flagged {int(meta['ik']['flagged'])}")
    assert 0.008 < np.median(rms) < 0.016 and rms.max() < 0.04
    assert np.abs(res.table[["st.ts.gap", "st.ai.gap"]].to_numpy()).max() < 1e-6
    assert (res.table["status"] == "optimal").all()
    bony = musclefit.solve_motion(model, musclefit.read_motion(ABD01_TRC), markers="model")
    assert bony.metadata["ik"]["markers"].startswith("the model's bony landmarks")
    assert np.median(bony.table["ik.rms"]) > 0.03


def test_cli_markers_option(tmp_path, monkeypatch, capsys):
    from musclefit.cli import main

    monkeypatch.chdir(tmp_path)
    rc = main(["solve", str(ABD01_TRC), "-o", "a.csv", "-q", "--markers", "nothere.trc"])
    err = capsys.readouterr().err
    assert rc != 0 and "nothere.trc" in err and "Traceback" not in err
    static = static_trial(tmp_path)
    rc = main(["solve", str(ABD01_TRC), "-o", str(tmp_path / "b.csv"), "-q", "--markers", str(static)])
    assert rc == 0
    meta = json.loads((tmp_path / "b.csv.json").read_text())["metadata"]
    assert meta["ik"]["placement"]["source"] == "static.trc (static trial, 50 frames)"
    assert meta["requested"]["markers"] == str(static)
    rc = main(["solve", str(ABD01_TRC), "-o", str(static), "-q", "--markers", str(static), "--force"])
    assert rc != 0 and "Traceback" not in capsys.readouterr().err  # the static trial is an input
    units = json.loads((tmp_path / "b.csv.json").read_text())["units"]
    assert units["ik.rms"] == "m" and units["ik.error.AA"] == "m" and units["scapula.x"] == "rad"


def test_trc_with_angles_only_girdle_unchanged(model):
    """A motion CSV of ISB angles keeps the measured girdle (no landmarks to fit)."""
    import musclefit

    csv = SETH_MARKERS.parents[2] / "motion" / "seth2019" / "ABD01.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("error", ik.MarkerPlacementWarning)
        res = musclefit.solve_motion(model, musclefit.read_motion(csv)[:20])
    assert res.metadata["girdle"] == "measured" and res.metadata["ik"] is None


# --------------------------------------------------------------------------- bad static trials
def _blank_marker(path, marker: str):
    """The static trial with every cell of ``marker`` empty (a marker never seen)."""
    lines = path.read_text().splitlines(True)
    names = lines[3].rstrip("\n").split("\t")
    col = names.index(marker)
    out = lines[:5]
    for ln in lines[5:]:
        cells = ln.rstrip("\n").split("\t")
        cells[col:col + 3] = ["", "", ""]
        out.append("\t".join(cells) + "\n")
    path.write_text("".join(out))
    return path


def test_bad_static_trials_are_named(model, tmp_path, capsys):
    from musclefit.cli import main

    static = _blank_marker(static_trial(tmp_path), "ts")
    inp = ik.read_landmarks(model, ABD01_TRC)
    with pytest.raises(MotionDataError, match="static.trc.*TS.*every frame|static.trc.*every frame.*TS"):
        ik.choose_placement(model, inp, static)
    rc = main(["solve", str(ABD01_TRC), "-o", str(tmp_path / "r.csv"), "-q", "--markers", str(static)])
    err = capsys.readouterr().err
    assert rc != 0 and "static.trc" in err and "Traceback" not in err
    assert not (tmp_path / "r.csv").exists()
    # a static trial whose markers move: the opening window is gone, and so is the default's placement
    moving = ik.IKInput({k: v[450:] for k, v in inp.positions.items()}, inp.time[450:], inp.rows[450:], inp.source,
                        inp.units, inp.mapping, inp.thorax_rotation[450:])
    with pytest.warns(ik.MarkerPlacementWarning):
        assert ik.choose_placement(model, moving) is None


def test_part_of_a_trc_is_fitted_on_its_own_frames(model):
    """A motion made of every other frame, or a part, of a .trc: IK fits those frames (the
    markers placed on the file's opening frames all the same)."""
    import musclefit
    from musclefit.kinematics import motion_kinematics

    whole = musclefit.read_motion(ABD01_TRC)
    for part in (whole[::2], whole[400:600]):
        kin = motion_kinematics(model, part)
        assert kin.girdle == "ik" and kin.ik.n_frames == part.n_frames
        assert np.array_equal(kin.ik.time, part.time)
        assert kin.ik.placement.source.startswith("ABD01.trc, opening frames (lines 6-106")
    inp = ik.read_landmarks(model, ABD01_TRC)
    with pytest.raises(MotionDataError, match=r"t = 0.005 s is not a frame of this landmark file"):
        inp.at_times(np.array([0.0, 0.005]))


def test_markers_without_the_ik_girdle_are_refused(model):
    import musclefit

    csv = SETH_MARKERS.parents[2] / "motion" / "seth2019" / "ABD01.csv"
    with pytest.raises(ProblemError, match="--markers model: the markers are fitted by the ik girdle only"):
        musclefit.solve_motion(model, musclefit.read_motion(csv)[:5], markers="model")
    with pytest.raises(ProblemError, match="not by --girdle rhythm"):
        musclefit.solve_motion(model, musclefit.read_motion(ABD01_TRC)[:5], girdle="rhythm", markers="opening")


def test_model_file_marker_names_are_the_fitted_landmarks():
    from musclefit.model.spec import MARKER_NAMES

    assert MARKER_NAMES == ik.FITTED_LANDMARKS  # spec keeps its own copy (no ik import at model load)
