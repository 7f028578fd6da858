"""Scaling a model to a subject: analytic checks first, then round trips and the real model."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import musclefit
from musclefit.errors import MotionDataError, MusclefitError
from musclefit.model import resolve_model
from musclefit.model.spec import load_spec
from musclefit.scale import (DE_LEVA, _scale_inertia, apply_scaling, model_landmarks, scale_model,
                             template_body_mass)

from conftest import REPO

ISB = ("IJ", "PX", "C7", "T8", "SC", "AC", "AA", "TS", "AI", "GH", "EL", "EM")


@pytest.fixture(scope="module")
def template():
    return load_spec(resolve_model("das4_shoulder"))


def _static(spec, frames=3):
    return {k: np.tile(v, (frames, 1)) for k, v in model_landmarks(spec).items() if k in ISB}


def test_inertia_of_a_scaled_box_is_the_box_of_scaled_sides():
    m, a, b, c = 2.0, 0.3, 0.2, 0.1
    box = lambda m, a, b, c: m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])  # noqa: E731
    s = np.array([1.2, 0.9, 1.5])
    got = _scale_inertia(box(m, a, b, c), 3.0 / m, s)
    assert np.allclose(got, box(3.0, a * s[0], b * s[1], c * s[2]), rtol=1e-12)


def test_round_trip_recovers_known_factors_and_every_point(template):
    true = {"thorax": np.full(3, 1.07), "clavicle": np.full(3, 1.08), "scapula": np.full(3, 0.93),
            "humerus": np.full(3, 1.12), "ulna": np.full(3, 1.12), "radius": np.full(3, 1.12), "hand": np.full(3, 1.12)}
    subject, _ = apply_scaling(template, true, 80.0)
    spec, rep = scale_model("das4_shoulder", 80.0, static_trial=_static(subject))
    for b in ("thorax", "clavicle", "scapula", "humerus"):
        assert np.allclose(rep.factors[b], true[b], atol=1e-10), b
    for m1, m2 in zip(spec.muscles, subject.muscles):
        for (b1, p1), (b2, p2) in zip(m1.points, m2.points):
            assert b1 == b2 and np.allclose(p1, p2, atol=1e-10)
    assert np.allclose(spec.ellipsoid_radii, template.ellipsoid_radii * 1.07)
    assert np.allclose(spec.joints["GH"].location, template.joints["GH"].location * 0.93)
    assert np.allclose(spec.glenoid_centre, template.glenoid_centre * 0.93)
    assert np.allclose(spec.glenoid_normal, template.glenoid_normal)  # uniform: directions unchanged


def test_anisotropic_thorax_from_its_landmarks(template):
    true = {"thorax": np.array([1.0, 1.1, 0.9])}  # taller, shallower; the lateral axis has no landmark pair
    subject, _ = apply_scaling(template, true, 75.0)
    _, rep = scale_model("das4_shoulder", 75.0, static_trial=_static(subject))
    f = rep.factors["thorax"]
    assert f[1] > 1.05 and f[2] < 0.95  # height and depth recovered in direction (pairs are not axis-aligned)
    assert rep.measurements["thorax_width"]["ratio"] == pytest.approx(f[0])


def test_uniform_scaling_scales_fibres_and_strength_as_geometry_says(template):
    s = 1.1
    mt = template_body_mass(template)
    spec, rep = apply_scaling(template, {b: np.full(3, s) for b in template.bones}, mt * s ** 3)
    assert rep.fibre_fit_rms < 1e-9
    for a, b in zip(template.muscles, spec.muscles):
        assert b.optimal_fiber_length == pytest.approx(s * a.optimal_fiber_length, rel=1e-7)
        assert b.tendon_slack_length == pytest.approx(s * a.tendon_slack_length, rel=1e-6, abs=1e-9)
        assert b.max_isometric_force == pytest.approx(s ** 2 * a.max_isometric_force, rel=1e-7)
    L0 = musclefit.load_model("das4_shoulder").muscle_lengths()
    from musclefit.model.shoulder import ShoulderModel, build_functions

    m1 = ShoulderModel(spec=spec, muscles=spec.muscles, functions=build_functions(spec, spec.muscles))
    assert np.allclose(m1.muscle_lengths(), s * L0, rtol=1e-9)  # every path, wraps included, scales by s


def test_mass_only_scaling_uses_de_leva(template):
    spec, rep = scale_model("das4_shoulder", 62.0, sex="female")
    f = DE_LEVA["female"]
    assert spec.bones["humerus"].mass == pytest.approx(f["humerus"] * 62.0)
    assert spec.bones["hand"].mass == pytest.approx(f["hand"] * 62.0)
    assert spec.bones["ulna"].mass + spec.bones["radius"].mass == pytest.approx(f["forearm"] * 62.0)
    ratio = 62.0 / template_body_mass(template, "female")
    assert spec.bones["scapula"].mass == pytest.approx(template.bones["scapula"].mass * ratio)
    for a, b in zip(template.muscles, spec.muscles):
        assert b.max_isometric_force == pytest.approx(a.max_isometric_force * ratio, rel=1e-6)
        assert b.optimal_fiber_length == pytest.approx(a.optimal_fiber_length, rel=1e-9)
    assert template_body_mass(template) == pytest.approx(75.44, abs=0.05)


def test_scaled_model_solves_in_equilibrium(tmp_path, template):
    true = {"thorax": np.full(3, 0.95), "clavicle": np.full(3, 0.97), "scapula": np.full(3, 1.04),
            "humerus": np.full(3, 0.9)}
    subject, _ = apply_scaling(template, true, 60.0)
    out = tmp_path / "subject.toml"
    scale_model("das4_shoulder", 60.0, static_trial=_static(subject), out=out, name="subject")
    m = musclefit.load_model(out)
    assert m.name == "subject" and m.spec.extra["scaled"]["body_mass_kg"] == 60.0
    res = musclefit.solve_motion(m, musclefit.read_motion(REPO / "datasets" / "motion" / "seth2019" / "ABD21.csv")[::60])
    ok = res.table["status"] == "optimal"
    assert ok.all()
    assert res.table.loc[ok, "residual.force"].max() <= 1e-6 and res.table.loc[ok, "residual.moment"].max() <= 1e-6
    assert "scaled from das4_shoulder.toml" in out.read_text() and "MIT License" in out.read_text()


def test_shipped_subject_trial_scales(tmp_path):
    """The Seth 2019 landmarks (no clavicle landmarks: the clavicle falls back to thorax and scapula)."""
    tr = REPO / "datasets" / "sources" / "seth2019" / "markers" / "ABD01.trc"
    spec, rep = scale_model("das4_shoulder", 70.0, static_trial=tr)
    assert rep.measurements["clavicle"]["fallback"] == "thorax_width and scapula"
    assert 0.75 < rep.factors["humerus"][0] < 0.95  # that subject's upper arm is shorter than DAS4's cadaver's


@pytest.mark.parametrize("mass, message", [(0.0, "> 0"), (-5.0, "> 0"), (500.0, "outside"), (float("nan"), "> 0")])
def test_bad_body_mass(mass, message):
    with pytest.raises(MusclefitError, match=message):
        scale_model("das4_shoulder", mass)


def test_static_trial_missing_a_landmark_is_named(template):
    st = _static(template)
    del st["TS"], st["AI"], st["AA"]
    with pytest.raises(MotionDataError, match=r"measurement 'scapula' needs .*AA-TS.*the trial has"):
        scale_model("das4_shoulder", 70.0, static_trial=st)


def test_factor_outside_range_is_refused(template):
    st = {k: v * 3.0 for k, v in _static(template).items()}  # e.g. a unit error
    with pytest.raises(MotionDataError, match=r"scale factor of 3 .*outside \[0.5, 2\]"):
        scale_model("das4_shoulder", 70.0, static_trial=st)


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "musclefit.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


def test_scale_command_and_its_refusals(tmp_path):
    out = tmp_path / "s.toml"
    r = run("scale", "--body-mass-kg", "70", "--size", "humerus=0.27", "-o", out)
    assert r.returncode == 0, r.stderr
    assert "measurement humerus: ratio" in r.stdout and out.exists()
    m = musclefit.load_model(out)
    gh_el = np.linalg.norm(m.spec.landmarks["EL"][1] - m.spec.landmarks["GH"][1])
    assert gh_el == pytest.approx(0.27, abs=1e-6)  # the model file keeps 1e-6 m
    for args, msg in [(["--body-mass-kg", "0"], "> 0"), (["--body-mass-kg", "900"], "outside"),
                      (["--body-mass-kg", "70", "--size", "elbow=0.3"], "unknown measurement 'elbow'"),
                      (["--body-mass-kg", "70", "--model", REPO / "README.md"], "README.md")]:
        bad = tmp_path / "bad.toml"
        r = run("scale", *args, "-o", bad)
        assert r.returncode == 2 and msg in r.stderr and r.stderr.count("error:") == 1, (args, r.stderr)
        assert not bad.exists() and not list(tmp_path.glob(".*tmp*"))
    keep = tmp_path / "notes.toml"
    keep.write_text("my notes\n")
    r = run("scale", "--body-mass-kg", "70", "-o", keep)
    assert r.returncode == 2 and "not a musclefit model file" in r.stderr and keep.read_text() == "my notes\n"


def test_solve_with_a_body_mass(tmp_path, monkeypatch):
    monkeypatch.setenv("MUSCLEFIT_CACHE", str(tmp_path / "cache"))
    mo = tmp_path / "m.csv"
    musclefit.motion.write_motion_csv(musclefit.read_motion(REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv")[::100], mo)
    r = run("solve", mo, "--body-mass-kg", "55", "-o", tmp_path / "r.csv", "-q")
    assert r.returncode == 0, r.stderr
    meta = musclefit.read_results(tmp_path / "r.csv").metadata
    assert meta["model"] == "das4_shoulder_55kg"


def test_a_landmark_csv_static_trial_scales_without_placing_markers(template, tmp_path):
    """Marker placement reads .trc/.c3d files (their thorax frame); a landmark CSV still scales."""
    import pandas as pd

    st = _static(template)
    csv = tmp_path / "static.csv"
    pd.DataFrame({f"{k}.{a}": v[:, i] for k, v in st.items() for i, a in enumerate("xyz")}).to_csv(csv, index=False)
    spec, rep = scale_model("das4_shoulder", 70.0, static_trial=csv)
    assert spec.markers == {} and rep.placement is None
    assert np.allclose(rep.factors["humerus"], 1.0, atol=1e-6)  # the template's own landmarks
