"""The problems/ catalogue: every file reproduces its stored values; bad files fail clearly.

Also: the runner's comparison on a toy runner with a hand-checkable answer, the CLI exit
codes, and physics checks of the Barrientos and Seth studies' own outputs (optimality of
each criterion against the other's solution, equilibrium, load effect).
"""
from __future__ import annotations

import json
import math
import pathlib
import shutil
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from musclefit.errors import MusclefitError
from musclefit.sources import SETH_OSIM
from musclefit.problems import RUNNERS, load_problem, run_command, run_problem, update_stored_values

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
FILES = sorted(p.name for p in PROBLEMS.glob("*.toml"))
# full-model solves over many frames: more than a few seconds each
SLOW = {"seth2019_abduction.toml", "seth2019_flexion.toml", "invivo_gh_force.toml", "seth2019_peers.toml"}

_cache: dict[str, dict] = {}


def _run(fname: str, tmp_path_factory) -> dict:
    """run_problem once per file per session (the physics tests reuse the outputs)."""
    if fname not in _cache:
        out = tmp_path_factory.mktemp(pathlib.Path(fname).stem)
        _cache[fname] = run_problem(PROBLEMS / fname, out)
    return _cache[fname]


def test_catalogue_has_the_studies():
    assert {"barrientos2005_abduction.toml", "seth2019_abduction.toml", "seth2019_flexion.toml",
            "mejia2025_deltoid.toml", "song2018_rhythm.toml", "niyetkaliyev2017_abduction.toml"} <= set(FILES)
    kinds = {load_problem(PROBLEMS / f)["problem"]["kind"] for f in FILES}
    assert kinds <= set(RUNNERS)


@pytest.mark.parametrize("fname", [pytest.param(f, marks=pytest.mark.slow) if f in SLOW else f for f in FILES])
def test_problem_file_meets_its_expectations(fname, tmp_path_factory):
    res = _run(fname, tmp_path_factory)
    assert res["checks"], f"{fname}: a problem file without [[expected]] values tests nothing"
    bad = [f"{c['quantity']}: got {c['value']!r}, stored {c['expected']!r} (rtol {c['rtol']})"
           for c in res["checks"] if not c["ok"]]
    assert not bad, f"{fname}:\n" + "\n".join(bad)
    assert res["passed"] and res["n_failed"] == 0
    out = pathlib.Path(res["outdir"])
    assert res["report"] and (out / "report.md").stat().st_size > 500
    saved = json.loads((out / "checks.json").read_text())
    assert saved["passed"] and len(saved["checks"]) == len(res["checks"])


# ----------------------------------------------------------------------------- bad input
def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD_HEAD = '[problem]\nname = "{name}"\nkind = "song2018_rhythm"\ntitle = "t"\nsource = "s"\n'


def test_missing_file_names_it(tmp_path):
    p = tmp_path / "nope.toml"
    with pytest.raises(MusclefitError, match=r"nope\.toml: no such problem file"):
        load_problem(p)
    with pytest.raises(MusclefitError, match="nope.toml"):
        run_problem(p, tmp_path / "out")


def test_not_toml(tmp_path):
    p = _write(tmp_path, "broken.toml", "[problem\nname = 1\n")
    with pytest.raises(MusclefitError, match=r"broken\.toml: is not valid TOML"):
        load_problem(p)


def test_no_problem_table(tmp_path):
    p = _write(tmp_path, "empty.toml", "[parameters]\nx = 1\n")
    with pytest.raises(MusclefitError, match=r"empty\.toml: has no \[problem\] table"):
        load_problem(p)


def test_unknown_kind_lists_known_kinds(tmp_path):
    p = _write(tmp_path, "odd.toml", '[problem]\nname = "odd"\nkind = "no_such_kind"\n')
    with pytest.raises(MusclefitError) as ei:
        load_problem(p)
    msg = str(ei.value)
    assert "odd.toml" in msg and "'no_such_kind'" in msg
    for k in RUNNERS:
        assert k in msg


def test_name_must_be_the_file_stem(tmp_path):
    p = _write(tmp_path, "right.toml", GOOD_HEAD.format(name="wrong"))
    with pytest.raises(MusclefitError, match=r"right\.toml: \[problem\] name = 'wrong' differs .*name = 'right'"):
        load_problem(p)


@pytest.mark.parametrize("entry, match", [
    ('quantity = "a"\nrtol = 0\n', r"entry 1 \(a\): value = None must be a finite number"),
    ('quantity = "a"\nvalue = 1.0\n', r"entry 1 \(a\): rtol = None"),
    ('quantity = "a"\nvalue = "x"\nrtol = 0\n', r"value = 'x' must be a finite number"),
    ('quantity = "a"\nvalue = 1.0\nrtol = -1\n', r"rtol = -1 must be >= 0"),
    ('value = 1.0\nrtol = 0\n', r"entry 1 has no quantity name"),
    ('quantity = "a"\nvalue = 1.0\nrtol = 0\npaper = "13 kg"\n', r"paper = '13 kg' must be a number"),
])
def test_malformed_expected_entry(tmp_path, entry, match):
    p = _write(tmp_path, "p.toml", GOOD_HEAD.format(name="p") + "\n[[expected]]\n" + entry)
    with pytest.raises(MusclefitError, match=match) as ei:
        load_problem(p)
    assert str(ei.value).startswith(str(p))


def test_duplicate_quantity(tmp_path):
    e = '\n[[expected]]\nquantity = "a"\nvalue = 1.0\nrtol = 0\n'
    p = _write(tmp_path, "p.toml", GOOD_HEAD.format(name="p") + e + e)
    with pytest.raises(MusclefitError, match="entry 2 \\(a\\): quantity 'a' appears twice"):
        load_problem(p)


# ----------------------------------------------------------------------------- toy runner
def toy_runner(problem, outdir):
    """Static moment of a uniform rod held horizontal: M = m g L / 2 (hand-checkable)."""
    p = problem["parameters"]
    (outdir / "report.md").write_text("# toy\n")
    return {"moment_Nm": p["mass_kg"] * 9.81 * p["length_m"] / 2, "flag": 1.0, "nan": math.nan}


TOY = ('[problem]\nname = "toy"\nkind = "toy"\ntitle = "rod"\nsource = "hand"\n\n[parameters]\n'
       'mass_kg = 2.0   # a comment the updater must keep\nlength_m = 0.5\n\n'
       '[[expected]]\nquantity = "moment_Nm"\nunit = "N m"\npaper = 5.0\nvalue = {m}\nrtol = {r}\nnote = "m g L / 2"\n\n'
       '[[expected]]\nquantity = "flag"\nunit = "1"\nvalue = {f}\nrtol = 0\n')


@pytest.fixture
def toy(monkeypatch, tmp_path):
    monkeypatch.setitem(RUNNERS, "toy", f"{__name__}:toy_runner")

    def make(m="4.905", r="1e-9", f="1.0", extra=""):
        return _write(tmp_path, "toy.toml", TOY.format(m=m, r=r, f=f) + extra)
    return make


def test_toy_exact_answer_passes(toy, tmp_path):
    res = run_problem(toy(), tmp_path / "out")
    assert res["passed"], res["checks"]
    c = res["checks"][0]
    assert c["value"] == pytest.approx(2.0 * 9.81 * 0.5 / 2) and c["paper"] == 5.0
    assert res["report"].endswith("report.md")


@pytest.mark.parametrize("stored, rtol, ok", [
    ("4.9", "1e-3", False),        # |4.905 - 4.9| / 4.905 = 1.02e-3: just outside 1e-3
    ("4.9", "2e-3", True),
    ("4.95", "1e-3", False),
    ("4.905", "0", True),          # rtol 0: |diff| <= 1e-9 (m g L / 2 = 4.905 exactly in binary halving)
    ("4.90500001", "0", False),    # 1e-8 off
])
def test_toy_tolerances(toy, tmp_path, stored, rtol, ok):
    res = run_problem(toy(m=stored, r=rtol), tmp_path / "out")
    assert res["checks"][0]["ok"] is ok
    assert res["passed"] is ok


def test_toy_missing_and_nan_quantities_fail(toy, tmp_path):
    extra = ('\n[[expected]]\nquantity = "not_returned"\nvalue = 1.0\nrtol = 0\n'
             '\n[[expected]]\nquantity = "nan"\nvalue = 1.0\nrtol = 0.5\n')
    res = run_problem(toy(extra=extra), tmp_path / "out")
    by = {c["quantity"]: c for c in res["checks"]}
    assert by["moment_Nm"]["ok"] and by["flag"]["ok"]
    assert not by["not_returned"]["ok"] and by["not_returned"]["missing"]
    assert not by["nan"]["ok"]
    assert not res["passed"] and res["n_failed"] == 2


def test_run_command_exit_codes_and_table(toy, tmp_path, capsys):
    good = toy()
    assert run_command(SimpleNamespace(problem=str(good), output=str(tmp_path / "o1"))) == 0
    out = capsys.readouterr().out
    assert "quantity" in out and "musclefit" in out and "paper" in out and "expected" in out
    assert "moment_Nm" in out and "report:" in out
    bad = toy(m="5.5")
    assert run_command(SimpleNamespace(problem=str(bad), output=str(tmp_path / "o2"))) == 1
    assert "FAIL" in capsys.readouterr().out


def test_cli_maps_bad_input_to_2(tmp_path, capsys):
    from musclefit.cli import main

    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "missing.toml" in err and err.count("\n") == 1


def test_update_stored_values_keeps_the_rest(toy, tmp_path):
    p = toy(m="7.0", r="1e-6", f="0.0")
    res = run_problem(p, tmp_path / "o")
    assert res["n_failed"] == 2
    changed = update_stored_values(p, res["values"])
    assert sorted(changed) == ["flag", "moment_Nm"]
    text = p.read_text()
    assert "# a comment the updater must keep" in text and 'note = "m g L / 2"' in text and "paper = 5.0" in text
    assert run_problem(p, tmp_path / "o2")["passed"]


# ----------------------------------------------------------------------------- physics of the studies
def _table(path):
    return pd.read_csv(path)  # a plain CSV (metadata in the sidecar)


def _forces(t):
    return t[[c for c in t.columns if c.startswith("force.")]].to_numpy()


def test_barrientos_criteria_are_each_optimal(tmp_path_factory):
    """Both runs solve the same constraints: each solution must be no worse than the other's
    in its own criterion, posture by posture: sum F^2 for force2, sum a^2 for activation2
    (a = F / (F0 fl(l)), the activation the results table reports for both runs)."""
    import musclefit

    res = _run("barrientos2005_abduction.toml", tmp_path_factory)
    out = pathlib.Path(res["outdir"])
    f2, a2 = _table(out / "sweep_force2.csv"), _table(out / "sweep_activation2.csv")
    assert (f2.status == "optimal").all() and (a2.status == "optimal").all()
    Ff, Fa = _forces(f2), _forces(a2)
    model = musclefit.load_model("das4_shoulder_barrientos2005", elements="shoulder")
    F0 = model.F0
    act = [f"activation.{e}" for e in model.element_names]
    Jf = lambda F: (F ** 2).sum(axis=1)  # noqa: E731
    Ja = lambda t: (t[act].to_numpy() ** 2).sum(axis=1)  # noqa: E731
    # the CSV keeps 6 significant digits: allow that rounding in the comparison
    assert np.all(Jf(Ff) <= Jf(Fa) * (1 + 1e-4))
    assert np.all(Ja(a2) <= Ja(f2) * (1 + 1e-4))
    # and they are different solutions (the test could fail if the criteria were mixed up)
    assert np.max(np.abs(Ff - Fa)) > 10.0
    # bounds 0 <= F <= F0 (F0 = PCSA x 30 N/cm^2)
    assert np.all(Ff >= -1e-6) and np.all(Ff <= F0 * (1 + 1e-5) + 1e-6)


def test_barrientos_sweep_mechanics(tmp_path_factory):
    """The deltoid works against the arm's gravity moment: its force at 90 deg exceeds that
    at 10 deg, and the GH reaction at 90 deg at least balances the arm's weight."""
    import musclefit

    res = _run("barrientos2005_abduction.toml", tmp_path_factory)
    t = _table(pathlib.Path(res["outdir"]) / "sweep_force2.csv")
    model = musclefit.load_model("das4_shoulder_barrientos2005", elements="shoulder")
    el = np.rad2deg(t["humerus.elevation"].to_numpy())
    delt = t[[f"force.{e}" for g in ("delt_scap", "delt_clav") for e in model.groups[g]]].sum(axis=1).to_numpy()
    i10, i90 = int(np.argmin(abs(el - 10))), int(np.argmin(abs(el - 90)))
    assert abs(el[i90] - 90) < 0.01 and delt[i90] > 2 * delt[i10]
    arm_w = 9.81 * sum(model.spec.bones[b].mass for b in ("humerus", "ulna", "radius", "hand"))
    assert t["gh.magnitude"][i90] > arm_w
    v = res["values"]
    assert v["force2_peak_deltoid_kgf"] == pytest.approx(v["force2_peak_deltoid_N"] / 9.80665)
    assert v["equations"] == 18 and v["unknowns"] == model.n_elements + 11


@pytest.mark.slow
@pytest.mark.parametrize("fname, t0, t2", [("seth2019_abduction.toml", "ABD01", "ABD21"),
                                           ("seth2019_flexion.toml", "FLX01", "FLX21")])
def test_seth_load_raises_gh_force(fname, t0, t2, tmp_path_factory):
    res = _run(fname, tmp_path_factory)
    v = res["values"]
    assert v[f"{t2}_peak_gh_N"] > 1.5 * v[f"{t0}_peak_gh_N"]
    assert v[f"{t0}_solved"] + v[f"{t0}_infeasible"] + v[f"{t0}_failed"] == v[f"{t0}_frames"]
    out = pathlib.Path(res["outdir"])
    t = _table(out / f"{t2}_results.csv")
    ok = t.status == "optimal"
    assert (t.loc[ok, "gh.stability"] <= 1 + 1e-4).all()
    assert (t.loc[ok, "residual.force"] < 1e-6).all()
    assert (out / "forces_vs_elevation.png").stat().st_size > 5000


def test_copied_problem_must_keep_its_name(tmp_path):
    src = PROBLEMS / "song2018_rhythm.toml"
    dst = tmp_path / "my_copy.toml"
    shutil.copy(src, dst)
    with pytest.raises(MusclefitError, match="my_copy.toml.*name = 'song2018_rhythm'"):
        run_problem(dst, tmp_path / "out")


def test_update_leaves_values_within_rtol_alone(toy, tmp_path):
    p = toy(m="4.9051", r="1e-3", f="0.0")
    res = run_problem(p, tmp_path / "o")
    assert update_stored_values(p, res["values"]) == ["flag"]
    assert "value = 4.9051\n" in p.read_text()
    assert update_stored_values(p, res["values"], only_failing=False) == ["moment_Nm"]
    assert "value = 4.905\n" in p.read_text()


def _variant(tmp_path, fname, replace: dict[str, str]) -> pathlib.Path:
    """A copy of a shipped problem file with some lines replaced (same stem, other folder)."""
    text = (PROBLEMS / fname).read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    text = text.replace('"../datasets/', f'"{ROOT}/datasets/')
    p = tmp_path / fname
    p.write_text(text)
    return p


def test_seth_unknown_trial_names_the_file(tmp_path):
    p = _variant(tmp_path, "seth2019_abduction.toml", {'trials = ["ABD01", "ABD21"]': 'trials = ["ABD99"]'})
    with pytest.raises(MusclefitError, match=r"seth2019_abduction\.toml: trial 'ABD99': .*ABD99\.csv does not exist"):
        run_problem(p, tmp_path / "out")


def test_seth_bad_frame_step(tmp_path):
    p = _variant(tmp_path, "seth2019_abduction.toml", {"frame_step = 10": "frame_step = 0"})
    with pytest.raises(MusclefitError, match=r"frame_step = 0: give an integer >= 1"):
        run_problem(p, tmp_path / "out")
    p = _variant(tmp_path, "seth2019_abduction.toml", {"frame_step = 10": "frame_step = 2.5"})
    with pytest.raises(MusclefitError, match=r"frame_step = 2.5 has the wrong type"):
        run_problem(p, tmp_path / "out")


def test_barrientos_bad_range(tmp_path):
    p = _variant(tmp_path, "barrientos2005_abduction.toml",
                 {"elevation_range_deg = [0.0, 150.0]": "elevation_range_deg = [150.0, 0.0]"})
    with pytest.raises(MusclefitError, match=r"barrientos2005_abduction\.toml: elevation_range_deg = \[150.0, 0.0\]"):
        run_problem(p, tmp_path / "out")


def test_barrientos_gravity_moment_is_what_the_solution_balances(tmp_path_factory):
    """At 90 deg the solved tensions times the effective moment arms must add up to the
    gravity moment |M_g| (the humerus moment equations, projected on M_g / |M_g|)."""
    import musclefit
    from musclefit.studies.barrientos2005 import gravity_moment_check

    res = _run("barrientos2005_abduction.toml", tmp_path_factory)
    model = musclefit.load_model("das4_shoulder_barrientos2005", elements="shoulder")
    q, r = gravity_moment_check(model, 0.0, 90.0, "song2018")  # the girdle the study uses
    assert q["gravity_moment_90_Nm"] == pytest.approx(res["values"]["gravity_moment_90_Nm"], rel=1e-9)
    t = _table(pathlib.Path(res["outdir"]) / "sweep_force2.csv")
    k = int(np.argmin(np.abs(np.rad2deg(t["humerus.elevation"].to_numpy()) - 90)))
    F = t[[f"force.{e}" for e in model.element_names]].to_numpy()[k]
    assert F @ r == pytest.approx(q["gravity_moment_90_Nm"], rel=1e-4)
    # the bound is a bound: a deltoid carrying a share s of |M_g| needs at least s |M_g| / max r
    share = res["values"]["force2_deltoid_moment_share_90"]
    assert 0 < share < 1
    delt = sum(F[model.element_names.index(e)] for g in ("delt_scap", "delt_clav") for e in model.groups[g])
    assert delt >= share * q["deltoid_alone_min_force_90_N"] * (1 - 1e-4)


def _read_all(problem):
    """What a runner does with its inputs: read every parameter (the catalogue checks it)."""
    return {k: problem["parameters"][k] for k in list(problem["parameters"].keys())}


def bad_runner(problem, outdir):
    _read_all(problem)
    return {"moment_Nm": "4.905"}


def test_runner_returning_text_is_a_clear_error(toy, monkeypatch, tmp_path):
    p = toy()
    monkeypatch.setitem(RUNNERS, "toy", f"{__name__}:bad_runner")
    with pytest.raises(MusclefitError, match=r"toy\.toml: the runner of kind 'toy' returned non-numeric values for moment_Nm"):
        run_problem(p, tmp_path / "o")


def test_numpy_scalars_are_numbers(toy, monkeypatch, tmp_path):
    monkeypatch.setitem(RUNNERS, "toy", f"{__name__}:np_runner")
    assert run_problem(toy(), tmp_path / "o")["passed"]


def np_runner(problem, outdir):
    _read_all(problem)
    return {"moment_Nm": np.float64(4.905), "flag": np.int64(1)}


def test_a_misspelt_parameter_fails_and_writes_nothing(toy, tmp_path):
    p = toy(extra="")
    text = p.read_text().replace("mass_kg", "mass_kgs", 1)
    p.write_text(text)
    out = tmp_path / "never"
    with pytest.raises(MusclefitError, match=r"toy\.toml: .*mass_kg"):
        run_problem(p, out)
    assert not out.exists() and not list(tmp_path.glob(".never.staging*"))


def test_barrientos_capacity_is_table3_times_30(tmp_path_factory):
    """F0 = PCSA x 30 N/cm^2 with the PCSAs of the seed's Table 3 (held in the problem file)."""
    res = _run("barrientos2005_abduction.toml", tmp_path_factory)
    t3 = load_problem(PROBLEMS / "barrientos2005_abduction.toml")["parameters"]["table3_pcsa_cm2"]
    v = res["values"]
    assert v["deltoid_F0_N"] == pytest.approx((t3["delt_scap"] + t3["delt_clav"]) * 30.0, rel=1e-5)
    assert v["supraspinatus_F0_N"] == pytest.approx(t3["supra"] * 30.0, rel=1e-5)
    assert v["table3_pcsa_max_abs_diff_cm2"] < 1e-3 and v["table3_parts_compared"] == 17


@pytest.mark.parametrize("fname", ["seth2019_abduction.toml", "seth2019_flexion.toml"])
def test_seth_subject_arm_mass_is_the_models(fname):
    """subject_arm_mass_kg (report only) is the arm of the subject's scaled Seth model (XML, no OpenSim)."""
    import xml.etree.ElementTree as ET

    osim = SETH_OSIM
    mass = {b.get("name"): float(b.findtext("mass")) for b in ET.parse(osim).iter("Body")}
    arm = sum(mass[b] for b in ("humerus", "ulna", "radius", "hand"))
    assert load_problem(PROBLEMS / fname)["parameters"]["subject_arm_mass_kg"] == pytest.approx(arm, abs=1e-4)
