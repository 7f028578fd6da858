"""Can the dynamic terms be trusted? (issue 11, part 5)

1. The residual analysis (:mod:`musclefit.motion.residual`) finds the noise and chooses a
   cut-off per recording; it sees through data that were low-pass filtered before.
2. The inertial loads dynamic mode puts into the equilibrium equations agree with an
   independent recursive Newton-Euler of the same motion (a DH chain, joint-space
   differentiation) and, at the chosen cut-off, much better than at 6 Hz with OpenSim's
   inverse dynamics of the Seth model (a different model and kinematics).
3. A known arm raise with landmark noise: the errors of omega, alpha and the GH inertial
   moment are bounded, with the chosen cut-off and with the fixed 6 Hz.

The measured values quoted in the comments come from ``benchmarks/dynamics_check.py``
(``benchmarks/results/dynamics_check.md``), which reports them all.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from musclefit.errors import MotionDataError
from musclefit.motion.residual import pooled_cutoff, residual_cutoff, residual_curve, rotation_cutoff

RATE = 100.0
T = np.arange(0, 10, 1 / RATE)


def _smooth(t, k=3, seed=0):
    """k columns of slow motion: a few sines below 2 Hz."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.2, 1.5, size=(4, k))
    a = rng.uniform(0.5, 1.5, size=(4, k))
    ph = rng.uniform(0, 2 * np.pi, size=(4, k))
    return np.sum(a[None] * np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]), axis=1)


# --------------------------------------------------------------------------- residual analysis
def test_residual_analysis_finds_the_noise_of_white_noise():
    sigma = 0.01
    x = _smooth(T) + np.random.default_rng(1).normal(0, sigma, (T.size, 3))
    fc, info = residual_cutoff(x, RATE)
    assert fc.shape == (3,) and info.residuals.shape == (info.cutoffs.size, 3)
    # the noise line's intercept estimates the noise RMS (white noise: a = 1.02-1.035 sigma)
    assert np.all(np.abs(info.intercept / sigma - 1.0) < 0.1), info.intercept
    assert not np.any(info.coloured)
    assert np.all((fc > 1.5) & (fc < 8.0)), fc
    # at the chosen cut-off the residual equals the noise estimate (Winter's rule)
    for j in range(3):
        assert np.interp(fc[j], info.cutoffs, info.residuals[:, j]) == pytest.approx(info.intercept[j], rel=1e-6)


def test_more_noise_lower_cutoff_and_shapes():
    x = _smooth(T, k=1)[:, 0]
    cuts = []
    for sigma in (0.002, 0.01, 0.05):
        fc, info = residual_cutoff(x + np.random.default_rng(2).normal(0, sigma, T.size), RATE)
        assert isinstance(fc, float) and np.ndim(info.intercept) == 0
        cuts.append(fc)
    assert cuts[0] > cuts[1] > cuts[2], cuts
    # a constant column has no cut-off (NaN) and does not disturb the others
    X = np.column_stack([x + np.random.default_rng(3).normal(0, 0.01, T.size), np.full(T.size, 2.0)])
    fc, info = residual_cutoff(X, RATE)
    assert np.isfinite(fc[0]) and np.isnan(fc[1]) and info.intercept[1] == 0.0
    # pooled: one value, and it sits between the columns' own when they differ in noise
    Y = np.column_stack([x + np.random.default_rng(4).normal(0, s, T.size) for s in (0.003, 0.03)])
    fcs, _ = residual_cutoff(Y, RATE)
    fp, pinfo = pooled_cutoff(Y, RATE)
    assert isinstance(fp, float) and pinfo.residuals.ndim == 1
    assert min(fcs) - 1e-9 <= fp <= max(fcs) + 1e-9


def test_prefiltered_data_are_recognised():
    # the same signal and noise, low-pass filtered at 12 Hz before the analysis (as the
    # shipped Seth 2019 landmarks were): no white noise up to Nyquist
    x = _smooth(T, k=2) + np.random.default_rng(5).normal(0, 0.01, (T.size, 2))
    b, a = signal.butter(4, 12.0 / (RATE / 2))
    xf = signal.filtfilt(b, a, x, axis=0)
    fc_raw, info_raw = residual_cutoff(x, RATE)
    fc, info = residual_cutoff(xf, RATE)
    assert not np.any(info_raw.coloured) and np.all(info.coloured)
    assert np.all(info.effective_rate < 0.7 * RATE)
    # with the fixed white-noise band [15, 30] Hz the line would find almost no noise and
    # a cut-off far higher than for the raw data; the effective band keeps it close
    fc_fixed, _ = residual_cutoff(xf, RATE, noise_band=(15.0, 30.0))
    assert np.all(fc_fixed > 1.5 * fc_raw)
    assert np.all(np.abs(fc - fc_raw) < 0.35 * fc_raw), (fc, fc_raw)


def test_residual_analysis_rejects_bad_input():
    with pytest.raises(MotionDataError, match="at least 10 frames"):
        residual_cutoff(np.zeros(5), RATE)
    with pytest.raises(MotionDataError, match="NaN"):
        residual_cutoff(np.r_[np.zeros(50), np.nan], RATE)
    with pytest.raises(MotionDataError, match="positive rate"):
        residual_curve(np.zeros(50), 0.0)
    with pytest.raises(MotionDataError, match="increasing"):
        residual_curve(np.zeros(50), RATE, cutoffs=[3, 2, 1, 4])
    with pytest.raises(MotionDataError, match="noise band"):
        residual_cutoff(np.random.default_rng(0).normal(size=200), RATE, noise_band=(10.0, 10.1))
    R = np.broadcast_to(np.eye(3), (50, 3, 3))
    with pytest.raises(MotionDataError, match="uniform"):
        rotation_cutoff(R, np.r_[np.arange(49) * 0.01, 1.0])
    with pytest.raises(MotionDataError, match="do not match"):
        rotation_cutoff(R, np.arange(40) * 0.01)


@pytest.fixture(scope="module")
def shipped(model):
    """FLX01 and ABD01 from their landmarks at 100 Hz and decimated to 50 Hz: static frames."""
    from musclefit.motion.dynamics_check import seth_trial
    from musclefit.kinematics import frames_from_motion

    out = {}
    for name in ("FLX01", "ABD01"):
        for dec in (1, 2):
            tr = seth_trial(name, dec)
            # the ISB angles straight from the landmarks (what these checks of the recordings' filtering
            # were measured on; the default for a .trc is now IK on placed markers)
            fr, _ = frames_from_motion(model, tr["motion"], girdle="measured")
            out[name, dec] = (tr["motion"], fr)
    return out


def test_recorded_trials_get_one_cutoff_at_100_and_50_hz(shipped):
    # measured: FLX01 3.61 / 3.56 Hz, ABD01 3.54 / 3.27 Hz (100 / 50 Hz); the shipped
    # landmarks were low-pass filtered before (their spectrum is empty above ~30 Hz): at
    # 100 Hz that is seen, and they are analysed as if sampled at ~48 Hz
    for name in ("FLX01", "ABD01"):
        c = {}
        for dec in (1, 2):
            motion, fr = shipped[name, dec]
            c[dec], info = rotation_cutoff(fr.R, motion.time)
            assert 2.5 < c[dec] < 5.0, (name, dec, c[dec])
            assert info.coloured == (dec == 1) and 40.0 < info.effective_rate <= 50.0 + 1e-9
            assert 0.5e-3 < info.intercept < 3e-3  # rad: the angular noise is ~0.1 deg
        assert abs(c[1] - c[2]) < 0.6, (name, c)


# --------------------------------------------------------------------------- inverse dynamics
def test_lumped_humerus_is_the_group_statics_uses(model):
    from musclefit.motion.dynamics_check import lumped_humerus
    from musclefit.statics import _hand_com, _humerus_group_inertia, body_points, frames_from_coordinates

    q = model.reference_coordinates()
    for elbow, pron, load in ((0.0, 0.0, 0.0), (1.2, 0.8, 2.0)):
        fr = frames_from_coordinates(model, q[None], elbow=elbow, pronation=pron, hand_load=load)
        o, com = body_points(model, fr)
        geo = {"origins": o, "com": com}
        sp = model.spec
        m_h, m_f = sp.bones["humerus"].mass, sum(sp.bones[x].mass for x in ("ulna", "radius", "hand"))
        hand = _hand_com(model, fr, geo)
        c = (m_h * com[:, 2] + m_f * com[:, 3] + load * hand) / (m_h + m_f + load)
        I = _humerus_group_inertia(model, fr, geo, c, hand)[0]
        R = fr.R[0, 2]
        body = lumped_humerus(model, elbow, pron, load)
        assert body.mass == pytest.approx(m_h + m_f + load)
        assert np.allclose(o[0, 2] + R @ body.com, c[0], atol=1e-12)
        assert np.allclose(R @ body.inertia @ R.T, I, atol=1e-12)


def test_newton_euler_chain_agrees_on_a_known_motion(model):
    from musclefit.motion.dynamics_check import (chain_inverse_dynamics, dynamic_frames, inertial_loads,
                                                 synthetic_arm_raise)
    from musclefit.motion.trc import landmarks_to_motion
    from musclefit.kinematics import frames_from_motion

    # a brisk 1 s raise (true peak inertial moment 4.7 N m), no noise
    m = landmarks_to_motion(synthetic_arm_raise(100.0, t_raise=1.0))
    fs, _ = frames_from_motion(model, m)
    il = inertial_loads(model, dynamic_frames(model, fs, m.time, 6.0))
    ch = chain_inverse_dynamics(model, fs, m.time, 6.0)
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x ** 2, axis=1))))  # noqa: E731
    assert rms(il["gh_moment"]) > 2.0
    # measured: 0.0041 N m RMS (0.2 %), 0.012 max; forces 0.017 N RMS
    assert rms(il["gh_moment"] - ch["moment_inertial"]) < 0.01
    assert np.abs(il["gh_moment"] - ch["moment_inertial"]).max() < 0.03
    assert rms(il["inertial"][:, 12:15] - ch["force_inertial"]) < 0.05
    # with gravity: the whole right-hand side of the humerus's equations
    assert rms(il["dynamic"][:, 15:18] - ch["moment"]) < 0.01
    assert rms(il["dynamic"][:, 12:15] - ch["force"]) < 0.05
    assert ch["cardan_middle_max_deg"] < 45.0


def test_newton_euler_chain_agrees_on_recorded_trials(model, shipped):
    from musclefit.motion.dynamics_check import chain_inverse_dynamics, dynamic_frames, inertial_loads

    rms = lambda x: float(np.sqrt(np.mean(np.sum(x ** 2, axis=1))))  # noqa: E731
    for (name, dec), (motion, fr) in shipped.items():
        for fc in (6.0, 3.0):
            M = inertial_loads(model, dynamic_frames(model, fr, motion.time, fc))["gh_moment"]
            ch = chain_inverse_dynamics(model, fr, motion.time, fc)
            # measured 1.1-2 % of the inertial moment's RMS (0.01-0.014 N m): the dynamic
            # terms are those of the motion musclefit is given; differences from the
            # filtering of Cardan angles instead of rotation-matrix entries
            assert rms(M - ch["moment_inertial"]) < 0.04 * rms(M), (name, dec, fc)


# --------------------------------------------------------------------------- known motion
# Worst case over noise realisations 0-2 (the benchmark: 0-4); measured worst of 0-4 in the
# comments as (omega rad/s, alpha rad/s^2, moment N m) with the chosen cut-off / at 6 Hz.
# True peaks: slow 3 s raise (1.19, 1.23, 0.53), brisk 1 s raise (3.58, 11.0, 4.74); the
# gravity moment at GH peaks at 9.19 N m.
BOUNDS_AUTO = {  # (t_raise, rate, noise_mm): omega, alpha, moment bounds with the chosen cut-off
    (3.0, 100.0, 1.0): (0.3, 0.8, 0.3), (3.0, 100.0, 2.0): (0.5, 1.0, 0.35),
    (3.0, 50.0, 1.0): (0.45, 0.9, 0.3), (3.0, 50.0, 2.0): (0.8, 1.2, 0.35),
    (1.0, 100.0, 1.0): (0.9, 5.5, 2.3), (1.0, 100.0, 2.0): (1.3, 6.5, 2.8),
    (1.0, 50.0, 1.0): (1.0, 6.5, 2.5), (1.0, 50.0, 2.0): (1.6, 8.0, 3.0),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BOUNDS_AUTO), ids=lambda c: f"{c[0]:.0f}s-{c[1]:.0f}Hz-{c[2]:g}mm")
def test_known_raise_with_landmark_noise(model, case):
    from musclefit.motion.dynamics_check import synthetic_errors

    t_raise, rate, noise = case
    r = synthetic_errors(model, rate, noise, t_raise=t_raise, seeds=range(3))
    e6, ea = r["errors"]["6.0"], r["errors"]["auto"]
    w, a, m = BOUNDS_AUTO[case]
    assert ea["omega_max"] < w and ea["alpha_max"] < a and ea["moment_max"] < m, ea
    # with the chosen cut-off the GH inertial moment is right to a fraction of the gravity
    # moment (at most ~22 % of 9.19 N m for the brisk raise, ~2 % for the slow one) ...
    assert ea["moment_max"] < (0.35 if t_raise > 2 else 3.0)
    # ... at 6 Hz it is not: 1-2 mm of landmark noise give errors of 15-34 N m, more than
    # the gravity moment and 3-60 times the true inertial moment (measured)
    assert e6["moment_max"] > 10.0 and e6["moment_max"] > 5 * ea["moment_max"], e6
    assert e6["alpha_max"] > 40.0
    # the cut-off chosen follows the motion: lower for the slow raise, and with more noise
    assert (max(ea["cutoffs_hz"]) < 1.0) if t_raise > 2 else (0.9 < min(ea["cutoffs_hz"]) < 2.5)


@pytest.mark.slow
def test_a_real_oscillation_survives_the_chosen_cutoff(model):
    # a 3 deg, 1.3 Hz wobble of the raised arm is real inertia (true peak 1.96 N m): with
    # 0.25 mm of noise the residual analysis keeps it (cut-off above 1.3 Hz)
    from musclefit.motion.dynamics_check import synthetic_errors

    r = synthetic_errors(model, 50.0, 0.25, t_raise=3.0, seeds=range(2), wobble_deg=3.0)
    ea, e6 = r["errors"]["auto"], r["errors"]["6.0"]
    assert r["truth"]["moment_peak"] > 1.5
    assert min(ea["cutoffs_hz"]) > 1.2
    assert ea["moment_max"] < 0.35 * r["truth"]["moment_peak"]  # measured 0.52 of 1.96
    assert e6["moment_max"] > 1.5 * r["truth"]["moment_peak"]  # measured 4.1


# --------------------------------------------------------------------------- OpenSim
@pytest.mark.slow
@pytest.mark.opensim
def test_opensim_inverse_dynamics_agrees_where_the_filter_removes_the_noise(model):
    from musclefit.crosscheck import opensim_available
    from musclefit.motion.dynamics_check import check_trial

    assert opensim_available(), "OpenSim 4.6 is needed for this cross-check (pip install -e '.[opensim]')"
    for dec in (1, 2):
        r = check_trial(model, "FLX01", decimate=dec, cutoffs=(6.0, "auto"))
        c6, ca = r["cutoffs"]
        # gravity moments: same trial, two models (Seth arm 3.23 kg, DAS4 3.73 kg)
        assert 1.0 < c6["gh_gravity_peak_Nm"] / c6["opensim_gravity_peak_Nm"] < 1.25
        # the inertial moments agree twice as well at the chosen cut-off as at 6 Hz
        # (measured 0.33 / 0.71 N m at 100 Hz, 0.28 / 0.64 at 50 Hz): what 6 Hz adds
        # above ~3.5 Hz is not shared by an independent pipeline, i.e. not inertia
        assert ca["opensim_rms_diff_Nm"] < 0.45, ca
        assert ca["opensim_rms_diff_Nm"] < 0.6 * c6["opensim_rms_diff_Nm"]
        assert max(ca["opensim_corr"]) > 0.9 and min(ca["opensim_corr"]) > 0.7, ca["opensim_corr"]
        # the Newton-Euler chain agrees with musclefit at either cut-off
        assert c6["chain_rms_diff_Nm"] < 0.03 and ca["chain_rms_diff_Nm"] < 0.03


# --------------------------------------------------------------------------- the benchmark
@pytest.mark.slow
def test_benchmark_script_writes_its_tables(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(repo / "benchmarks" / "dynamics_check.py"), "--quick", "--no-opensim",
                           "--no-solve", "--out", str(tmp_path)], capture_output=True, text=True, timeout=900, cwd=repo)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads((tmp_path / "dynamics_check_quick.json").read_text())
    md = (tmp_path / "dynamics_check_quick.md").read_text()
    assert {r["trial"] for r in res["trials"]} == {"FLX01", "ABD21"}
    assert {r["rate_hz"] for r in res["trials"]} == {100.0, 50.0}
    for r in res["trials"]:
        assert [c["cutoff"] for c in r["cutoffs"]] == [6.0, "auto", 2.0]
        assert 1.0 < r["cutoffs"][1]["cutoff_hz"] < 6.0
    assert res["synthetic"] and "| FLX01 | 100 |" in md and "Known motion" in md


def test_solve_chooses_the_cut_off_per_recording_and_records_it():
    """--mode dynamic with the default cut-off runs the residual analysis and says so."""
    import musclefit
    from musclefit.motion import read_motion

    model = musclefit.load_model()
    from conftest import REPO

    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "ABD21.csv")[:400]
    res = musclefit.solve_motion(model, mo, mode="dynamic")
    cut = res.metadata["cutoff"]
    assert cut["chosen"] == "auto" and 1.0 < res.metadata["cutoff_hz"] < 6.0
    assert res.metadata["requested"]["cutoff_hz"] == "auto"
    assert "low-pass cut-off" in res.summary(model)
    fixed = musclefit.solve_motion(model, mo, mode="dynamic", cutoff_hz=6.0).metadata
    assert fixed["cutoff_hz"] == 6.0 and fixed["cutoff"]["chosen"] == "given"
