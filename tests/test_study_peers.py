"""The peers study (issue 18, part 3): its readers, its alignment and least squares, its data, and a full run.

Fast: the RMR result files against their known shapes, names and the authors' own serratus
column; the timing files; time alignment, the MATLAB-style filter and the least-squares
reactions on synthetic cases with known answers; the derived replay files against their
inputs; the least squares on musclefit's own solution (it must give back musclefit's GH
force). Slow: the whole study against its stored values (as tests/test_problems.py does for
the registered studies), and, with OpenSim, the replay regenerated for one trial.
"""
from __future__ import annotations

import hashlib
import json
import pathlib

import numpy as np
import pandas as pd
import pytest

from musclefit.errors import MusclefitError
from musclefit.problems import RUNNERS, load_problem, run_problem
from musclefit.studies import peers

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "seth2019_peers.toml"
RMR = ROOT / "datasets" / "sources" / "rmr2023"
IK = ROOT / "datasets" / "sources" / "seth2019" / "ik"
MODELS = ROOT / "datasets" / "sources" / "seth2019" / "models"
TRIALS = ("ABD01", "ABD21", "FLX01", "FLX21")
FRAMES = {"ABD01": 1091, "ABD21": 772, "FLX01": 794, "FLX21": 709}
KIND = "seth2019_peers"


def _model_file(trial):
    return MODELS / ("seth2019_TSM_subject_2kgWeight.osim" if trial[3] == "2" else "seth2019_TSM_subject_noWeight.osim")


def _ik_columns(trial):
    lines = (IK / f"{trial}.mot").read_text().splitlines()
    head = lines.index("endheader") + 1
    return lines[head].split("\t")[1:]


@pytest.fixture(scope="module")
def registered():
    """The study's kind in the registry (until musclefit/problems.py lists it)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(RUNNERS, KIND, "musclefit.studies.peers:run")
        yield


# ----------------------------------------------------------------------------- the RMR files
@pytest.mark.parametrize("cond", peers.CONDITIONS)
@pytest.mark.parametrize("trial", TRIALS)
def test_rmr_file_shapes_and_names(trial, cond):
    r = peers.read_rmr(RMR / cond / peers.RMR_FILE.format(trial=trial))
    n = FRAMES[trial]
    assert r.n == n and r.activations.shape == (n, 33) and r.controls.shape == (n, 17)
    assert r.frequency == 100.0
    muscles = [a["name"] for a in peers.osim_actuators(_model_file(trial)) if a["kind"] != "CoordinateActuator"]
    assert list(r.muscles) == muscles
    # the file labels the actuator columns with the IK file's coordinate names, in its order
    assert list(r.labels[33:]) == _ik_columns(trial)
    # column 51: the authors' average_serratus_anterior.m, mean of columns 5-7
    np.testing.assert_allclose(r.serratus_mean, r.activations[:, 4:7].mean(axis=1), atol=1e-12)
    assert np.all(r.activations > -1e-6) and np.all(r.activations < 1 + 1e-6)
    assert np.allclose(r.time(0.0)[:3], [0.0, 0.01, 0.02])


def test_decoder_finds_the_string_array():
    arrays = peers.mat_string_arrays(RMR / "withGH" / peers.RMR_FILE.format(trial="ABD21"))
    assert len(arrays) == 1 and len(arrays[0]) == 50
    assert arrays[0][0] == "TrapeziusScapula_M" and arrays[0][32] == "BIC_brevis" and arrays[0][-1] == "pro_sup"


def test_read_rmr_refuses_what_it_cannot_read(tmp_path):
    import scipy.io as sio

    with pytest.raises(MusclefitError, match="no such RMR result file"):
        peers.read_rmr(tmp_path / "none.mat")
    sio.savemat(tmp_path / "a.mat", {"x": np.zeros(3)})
    with pytest.raises(MusclefitError, match="no 'xsol'"):
        peers.read_rmr(tmp_path / "a.mat")
    sio.savemat(tmp_path / "b.mat", {"xsol": np.zeros((4, 10))})
    with pytest.raises(MusclefitError, match=r"xsol is \(4, 10\)"):
        peers.read_rmr(tmp_path / "b.mat")


def test_actuator_order_of_the_model():
    acts = peers.osim_actuators(_model_file("ABD01"))
    assert len(acts) == 50
    assert all(a["kind"] != "CoordinateActuator" for a in acts[:33])
    ca = acts[33:]
    assert all(a["kind"] == "CoordinateActuator" for a in ca)
    coords = [a["coordinate"] for a in ca]
    # the same coordinates as the IK file, in another order (RMR's xsol follows this one)
    assert sorted(coords) == sorted(_ik_columns("ABD01")) and coords != _ik_columns("ABD01")
    assert coords[6:10] == ["elbow_flexion", "pro_sup", "scapula_elevation", "clav_prot"]
    assert [a["optimal_force"] for a in ca[8:]] == [1.0] * 9


def test_timing_files():
    per_frame = []
    for trial, published in (("ABD01", 234.6177995), ("ABD21", 166.4863911)):
        assert peers.read_rmr_timing(RMR / "tOptim_withGH_optCode.mat", trial) == pytest.approx(published, rel=1e-9)
    for trial in TRIALS:
        for f in ("tOptim_withGH_optCode.mat", "tOptim_withoutGH_optCode.mat"):
            per_frame.append(peers.read_rmr_timing(RMR / f, trial) / FRAMES[trial])
    # one solver at one setting: near-constant time per frame under the inferred order
    assert 0.19 < min(per_frame) and max(per_frame) < 0.23
    with pytest.raises(MusclefitError, match="no time for trial"):
        peers.read_rmr_timing(RMR / "tOptim_withGH_optCode.mat", "XYZ01")
    cmc = peers.read_cmc_timings(RMR / "CMC_Timings_allRun_3Hz_2022.txt")
    assert len(cmc) == 18 and cmc["ABD21"] == (1358.1796, 7.71)


def test_shipped_copies_match_the_readme():
    text = (RMR / "README.md").read_text()
    for f in sorted(RMR.rglob("*.mat")) + [RMR / "CMC_Timings_allRun_3Hz_2022.txt"]:
        assert hashlib.sha256(f.read_bytes()).hexdigest() in text, f
    assert (RMR / "LICENSE_data").read_bytes() == (ROOT / "datasets/sources/seth2019/LICENSE_data").read_bytes()


# ----------------------------------------------------------------------------- pieces with known answers
def test_align_times():
    t_ref = np.array([0.0, 0.01, 0.02, 0.05, 0.5])
    t = np.array([0.02, 0.0, 0.0100004, 0.03, 0.0505])
    idx = peers.align_times(t_ref, t, tol=1e-3)
    assert idx.tolist() == [1, 2, 0, 4, -1]
    assert peers.align_times([0.0], [], 1e-3).tolist() == [-1]


def test_matlab_lowpass_is_zero_phase_and_keeps_slow_signals():
    fs = 100.0
    t = np.arange(0, 10, 1 / fs)
    slow = np.sin(2 * np.pi * 0.3 * t)
    fast = 0.5 * np.sin(2 * np.pi * 20 * t)
    y = peers.matlab_lowpass(slow + fast + 2.0, fs)
    mid = slice(200, 800)
    np.testing.assert_allclose(y[mid], (slow + 2.0)[mid], atol=0.01)
    np.testing.assert_allclose(peers.matlab_lowpass(np.full(300, 3.0), fs), 3.0, atol=1e-12)
    _, u, a = peers.rmr_coordinates({"x": 0.2 * t + 1.0}, fs)
    # a ramp passes (the start-up transients of each pass die out within about a second)
    np.testing.assert_allclose(u["x"][150:-150], 0.2, atol=1e-4)
    np.testing.assert_allclose(a["x"][150:-150], 0.0, atol=1e-3)


def test_pair_stats_and_group_sums():
    a = np.array([1.0, 2.0, 3.0, np.nan])
    b = np.array([2.0, 4.0, 6.0, 1.0])
    s = peers.pair_stats(a, b)
    assert s["n"] == 3 and s["r"] == pytest.approx(1.0)
    assert s["rms"] == pytest.approx(np.sqrt((1 + 4 + 9) / 3)) and s["mean_diff"] == pytest.approx(-2.0)
    assert peers.pair_stats(a, b, mask=[True, False, False, False])["n"] == 1
    assert np.isnan(peers.pair_stats(np.ones(3), np.arange(3.0))["r"])  # a constant series has no r
    F = np.arange(12.0).reshape(3, 4)
    gs = peers.group_sums(F, ["a", "b", "c", "d"], {"ab": ("a", "b"), "d": ("d",)})
    np.testing.assert_allclose(gs["ab"], F[:, 0] + F[:, 1])
    np.testing.assert_allclose(gs["all"], F.sum(axis=1))
    with pytest.raises(MusclefitError, match="'Nope' is not a muscle group"):
        peers.group_elements({"X": ("a",)}, {"g": ["Nope"]})


def test_reactions_least_squares_known_answer():
    rng = np.random.default_rng(3)
    n, m, k, p = 5, 18, 7, 12
    A = rng.normal(size=(n, m, k + p))
    F = rng.uniform(0, 100, size=(n, k))
    r_true = rng.normal(scale=50, size=(n, p))
    b = np.einsum("nij,nj->ni", A[:, :, :k], F) + np.einsum("nij,nj->ni", A[:, :, k:], r_true)
    rows = np.array([True] * 9 + [False] * 9)
    ls = peers.reactions_least_squares(A, b, F, k, rows)
    np.testing.assert_allclose(ls["r"], r_true, atol=1e-8)
    assert np.all(ls["residual_force"] < 1e-8) and np.all(ls["residual_moment"] < 1e-8) and np.all(ls["rank"] == p)
    # an imbalance orthogonal to what the reactions can carry is left whole in the residual
    e = np.zeros((n, m))
    for i in range(n):
        q, _ = np.linalg.qr(A[i, :, k:], mode="complete")
        e[i] = 3.0 * q[:, p]
    ls2 = peers.reactions_least_squares(A, b + e, F, k, rows)
    np.testing.assert_allclose(ls2["r"], r_true, atol=1e-8)
    np.testing.assert_allclose(ls2["residual"], e, atol=1e-8)
    np.testing.assert_allclose(np.hypot(ls2["residual_force"], ls2["residual_moment"]), 3.0, rtol=1e-10)
    # a frame without forces is left out
    F[2] = np.nan
    assert np.all(np.isnan(peers.reactions_least_squares(A, b, F, k, rows)["r"][2]))


def test_least_squares_gives_back_musclefit_gh():
    """With musclefit's own forces (statically consistent) the least squares must return its GH force."""
    import musclefit
    from musclefit.motion import read_motion

    model = musclefit.load_model(_model_file("FLX21"))
    motion = read_motion(IK / "FLX21.mot", model=_model_file("FLX21"))[200:500:30]
    res = musclefit.solve_motion(model, motion)
    t = res.table
    assert t["status"].eq("optimal").all()
    F = t[[f"force.{e}" for e in model.element_names]].to_numpy(float)
    fr = model.frames_from_motion(motion)
    ls = peers.gh_from_forces(model, fr, F)
    np.testing.assert_allclose(ls["gh_magnitude"], t["gh.magnitude"].to_numpy(float), rtol=1e-6, atol=1e-6)
    assert ls["residual_force"].max() < 1e-6 and ls["residual_moment"].max() < 1e-6


# ----------------------------------------------------------------------------- the derived replay
@pytest.mark.parametrize("trial", TRIALS)
def test_derived_replay_file(trial):
    d = pd.read_csv(RMR / "derived" / f"{trial}_rmr_replay.csv.gz")
    names = [a["name"] for a in peers.osim_actuators(_model_file(trial)) if a["kind"] != "CoordinateActuator"]
    assert len(d) == FRAMES[trial] and d["frame"].tolist() == list(range(FRAMES[trial]))
    np.testing.assert_allclose(d["time"].to_numpy(), np.arange(FRAMES[trial]) / 100.0, atol=1e-9)
    for kind in ("active", "passive", "fv"):
        assert [f"{kind}.{m}" for m in names] == [c for c in d.columns if c.startswith(kind + ".")]
    assert (d[[f"passive.{m}" for m in names]].to_numpy() >= 0).all()
    fv = d[[f"fv.{m}" for m in names]].to_numpy()
    assert fv.min() > 0.3 and fv.max() < 1.8
    for c in peers.CONDITIONS:
        g = d[[f"gh.{c}.{a}" for a in "xyz"]].to_numpy()
        np.testing.assert_allclose(np.linalg.norm(g, axis=1), d[f"gh.{c}.magnitude"], rtol=1e-5)
        assert d[f"accel_mismatch_generalized_force.{c}"].median() < 0.5  # N m: the state was rebuilt right
    # the multipliers do not depend on the solution, the mismatch's generalized force hardly
    m = d[[f"accel_mismatch_generalized_force.{c}" for c in peers.CONDITIONS]].to_numpy()
    assert np.median(np.abs(m[:, 0] - m[:, 1])) < 0.01


def test_derived_provenance_names_the_shipped_inputs():
    prov = json.loads((RMR / "derived" / "provenance.json").read_text())
    assert prov["opensim_version"].startswith("version 4.6")
    sha = lambda p: hashlib.sha256((ROOT / p).read_bytes()).hexdigest()  # noqa: E731
    for trial in TRIALS:
        e = prov["trials"][trial]
        assert e["frames"] == FRAMES[trial]
        assert sha(e["model"]) == e["model_sha256"] and sha(e["ik"]) == e["ik_sha256"]
        for c in peers.CONDITIONS:
            assert sha(e["rmr"][c]["file"]) == e["rmr"][c]["sha256"]
        assert sha(f"datasets/sources/rmr2023/derived/{trial}_rmr_replay.csv.gz") == e["output_sha256"]


# ----------------------------------------------------------------------------- the problem file
def test_problem_file_loads_and_points_at_shipped_files(registered):
    p = load_problem(PROBLEM)
    assert p["problem"]["kind"] == KIND and len(p["expected"]) > 50
    par = p["parameters"]
    for key in ("ik_dir", "opensim_dir", "rmr_dir", "rmr_derived_dir"):
        assert (PROBLEM.parent / par[key]).resolve().is_dir(), key
    assert [t["trial"] for t in par["trials"]] == list(TRIALS)
    for t in par["trials"]:
        assert (PROBLEM.parent / t["model"]).resolve() == _model_file(t["trial"]).resolve()
    assert par["frame_step"] == 1
    # nothing machine-dependent is stored
    assert not [e for e in p["expected"] if e["quantity"].endswith("_mf_ms_per_frame")]


# ----------------------------------------------------------------------------- slow: the study
@pytest.fixture(scope="module")
def study(registered, tmp_path_factory):
    return run_problem(PROBLEM, tmp_path_factory.mktemp("seth2019_peers"))


@pytest.mark.slow
def test_study_meets_its_stored_values(study):
    bad = [f"{c['quantity']}: got {c['value']!r}, stored {c['expected']!r} (rtol {c['rtol']})"
           for c in study["checks"] if not c["ok"]]
    assert not bad, "\n".join(bad)
    out = pathlib.Path(study["outdir"])
    assert study["report"] and (out / "report.md").stat().st_size > 5000
    for trial in TRIALS:
        assert (out / f"{trial}_peers.png").stat().st_size > 20000
        assert (out / f"{trial}_group_forces.csv").is_file()
    assert json.loads((out / "checks.json").read_text())["passed"]
    assert study["wall_time_s"] < 240


@pytest.mark.slow
def test_study_numbers_hang_together(study):
    v = study["values"]
    for t in TRIALS:
        # RMR's force = active part + passive part, group by group
        for g in ("deltoid", "rotator_cuff", "all"):
            assert v[f"{t}_{g}_mean_rmrgh_N"] == pytest.approx(v[f"{t}_{g}_mean_rmrgh_active_N"]
                                                               + v[f"{t}_{g}_rmr_passive_mean_N"], rel=1e-9)
        # the groups are parts of the whole
        assert v[f"{t}_deltoid_mean_mf_N"] + v[f"{t}_rotator_cuff_mean_mf_N"] <= v[f"{t}_all_mean_mf_N"] + 1e-9
        # the least squares is calibrated on OpenSim's statically consistent forces ...
        assert v[f"{t}_os_ls_vs_own_gh_rms_N"] < 1.0 and v[f"{t}_os_ls_residual_force_max_N"] < 1.0
        # ... and gives RMR's replayed GH force back to within a few per cent
        assert v[f"{t}_rmrgh_ls_vs_own_gh_rms_N"] < 0.02 * v[f"{t}_gh_mean_rmrgh_N"]
        # OpenSim's floor: every muscle at >= 1 % of its strength
        assert v[f"{t}_os_floor_force_mean_N"] > 0
        assert v[f"{t}_compared"] >= v[f"{t}_frames"] - 10


# ----------------------------------------------------------------------------- with OpenSim: the replay
@pytest.mark.slow
@pytest.mark.opensim
def test_replay_regenerates_the_shipped_file(tmp_path):
    """``python -m musclefit.studies.peers derive-rmr`` for one trial gives the shipped file back.

    In a child process: OpenSim cannot share a process with casadi (imported by the tests above).
    """
    import os
    import subprocess
    import sys

    from musclefit.crosscheck import opensim_available

    if not opensim_available():
        pytest.fail("`import opensim` fails in a subprocess; install musclefit's test extra (OpenSim 4.6)")
    env = dict(os.environ, MUSCLEFIT_BACKGROUND_COMPILE="0")
    cmd = [sys.executable, "-m", "musclefit.studies.peers", "derive-rmr", "--trials", "FLX21", "--out", str(tmp_path)]
    proc = subprocess.run(cmd, check=False, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    new = pd.read_csv(tmp_path / "FLX21_rmr_replay.csv.gz")
    old = pd.read_csv(RMR / "derived" / "FLX21_rmr_replay.csv.gz")
    assert list(new.columns) == list(old.columns)
    np.testing.assert_allclose(new.to_numpy(float), old.to_numpy(float), rtol=1e-5, atol=1e-6)
