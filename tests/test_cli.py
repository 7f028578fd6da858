"""The musclefit command line: solve end to end, the results files, bad input."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from musclefit import cli
from musclefit.motion import read_motion, write_motion_csv
from musclefit.pipeline import read_results

from conftest import REPO

ABD01 = REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv"


@pytest.fixture(scope="module")
def short_motion(tmp_path_factory):
    """Every 25th frame of ABD01 (44 frames)."""
    p = tmp_path_factory.mktemp("motion") / "abd01_short.csv"
    write_motion_csv(read_motion(ABD01)[::25], p)
    return p


def run(*args):
    return subprocess.run([sys.executable, "-m", "musclefit.cli", *map(str, args)], capture_output=True, text=True)


@pytest.mark.parametrize("ext", ["csv", "parquet", "sto"])
def test_solve_writes_every_format(tmp_path, short_motion, ext):
    out = tmp_path / f"res.{ext}"
    r = run("solve", short_motion, "-o", out, "-q")
    assert r.returncode == 0, r.stderr
    assert "solved: 44" in r.stdout and "peak GH force" in r.stdout and "frames/s" in r.stdout
    assert out.exists()
    if ext == "sto":
        text = out.read_text()
        assert "endheader" in text and "inDegrees=no" in text and "force.delt_scap_1" in text
        return
    res = read_results(out)
    t = res.table
    assert len(t) == 44 and (t["status"] == "optimal").all()
    for col in ("time", "objective", "force.delt_scap_1", "activation.supra_1", "sc.x", "ac.y", "gh.z",
                "gh.glenoid.z", "gh.magnitude", "gh.stability", "st.ts", "st.ai", "residual.force",
                "residual.moment", "humerus.elevation"):
        assert col in t.columns
    assert res.metadata["model"] == "das4_shoulder" and res.metadata["criterion"] == "activation2"
    assert res.metadata["girdle"] == "measured" and res.metadata["mode"] == "static"
    assert "musclefit_version" in res.metadata
    assert t["residual.force"].max() < 1e-6 and t["residual.moment"].max() < 1e-6
    assert (t["gh.stability"] <= 1 + 1e-6).all()
    gh = t[["gh.x", "gh.y", "gh.z"]].to_numpy()
    assert np.allclose(np.linalg.norm(gh, axis=1), t["gh.magnitude"], rtol=1e-5)


def test_results_match_the_python_api(tmp_path, short_motion, model):
    import musclefit

    out = tmp_path / "r.csv"
    assert run("solve", short_motion, "-o", out, "-q").returncode == 0
    api = musclefit.solve_motion(model, read_motion(short_motion)).table
    cli_t = read_results(out).table
    f = [c for c in api.columns if c.startswith("force.")]
    assert np.allclose(api[f].to_numpy(), cli_t[f].to_numpy(), atol=1e-3)


def test_humerus_only_needs_a_girdle_source(tmp_path):
    mo = read_motion(ABD01)[::100]
    p = tmp_path / "hum.csv"
    write_motion_csv(mo.with_bones(clavicle=None, scapula=None), p)
    out = tmp_path / "r.csv"
    r = run("solve", p, "--girdle", "measured", "-o", out, "-q")
    assert r.returncode == 2 and "no clavicle, scapula columns" in r.stderr and "--girdle rhythm" in r.stderr
    assert not out.exists()
    r = run("solve", p, "--girdle", "rhythm", "-o", out, "-q")
    assert r.returncode in (0, 1), r.stderr
    assert read_results(out).metadata["girdle"] == "rhythm"


@pytest.mark.parametrize("args, message", [
    (["solve", "{motion}", "--model", "no_such_model", "-o", "{out}"], "unknown model 'no_such_model'"),
    (["solve", "{motion}", "--backend", "gurobi", "-o", "{out}"], "gurobi"),
    (["solve", "{motion}", "--criterion", "activation3", "--backend", "osqp", "-o", "{out}"], "osqp"),
    (["solve", "{motion}", "-o", "{tmp}/no_such_dir/r.csv"], "does not exist"),
    (["solve", "{motion}", "-o", "{tmp}/r.xlsx"], "unknown results format"),
    (["solve", "{tmp}/motion.xyz", "-o", "{out}"], "motion.xyz"),
    (["solve", "{tmp}/missing.csv", "-o", "{out}"], "missing.csv"),
    (["solve", "{motion}", "--hand-load-kg", "-2", "-o", "{out}"], "hand load"),
])
def test_bad_input_one_message_no_output(tmp_path, short_motion, args, message):
    (tmp_path / "motion.xyz").write_text("time\n0\n")
    out = tmp_path / "out.csv"
    argv = [a.format(motion=short_motion, out=out, tmp=tmp_path) for a in args]
    r = run(*argv)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert message in r.stderr
    assert r.stderr.count("error:") == 1
    assert not out.exists() and not list(tmp_path.glob("*.tmp*"))


def test_interrupt_keeps_a_marked_partial_file(tmp_path, short_motion, monkeypatch):
    import musclefit.pipeline as pl

    real = pl.iter_solve

    def interrupted(*a, **k):
        for i, r in real(*a, **k):
            yield i, r
            if i == 4:
                raise KeyboardInterrupt

    monkeypatch.setattr(pl, "iter_solve", interrupted)
    out = tmp_path / "r.csv"
    code = cli.main(["solve", str(short_motion), "-o", str(out), "-q"])
    assert code == 130
    assert not out.exists()
    part = tmp_path / "r.partial.csv"
    res = read_results(part)
    assert res.metadata["partial"] is True and len(res.table) == 5


def test_unsolved_frames_give_exit_status_one(tmp_path, short_motion):
    out = tmp_path / "r.csv"
    r = run("solve", short_motion, "--passive", "--model", "das4_shoulder_barrientos2005", "-o", out, "-q")  # seed 001 parameters: passive forces make frames infeasible
    t = read_results(out).table
    if (t["status"] == "optimal").all():
        pytest.fail("expected some infeasible frames with passive forces on the seed-001 parameters")
    assert r.returncode == 1 and "were not solved" in r.stderr
    bad = t[t["status"] == "infeasible"]
    assert bad["force.delt_scap_1"].isna().all()  # a failed frame is never reported as a result
    r2 = run("solve", short_motion, "--passive", "--model", "das4_shoulder_barrientos2005", "--accept-unsolved", "-o", out, "-q")
    assert r2.returncode == 0


def test_help_and_listing_commands():
    r = run("--help")
    assert r.returncode == 0 and "solve" in r.stdout and "models" in r.stdout
    r = run("solve", "--help")
    assert "--criterion" in r.stdout and "--girdle" in r.stdout and "--mode" in r.stdout
    r = run("backends")
    assert r.returncode == 0 and "clarabel" in r.stdout and "daqp" in r.stdout


def test_every_option_has_a_help_text_that_states_its_default():
    import argparse

    parser = cli.build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    checked = 0
    for name, sp in subs.choices.items():
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            where = f"musclefit {name} {'/'.join(a.option_strings) or a.dest}"
            assert a.help and len(a.help) > 10, f"{where}: no help text"
            if a.option_strings and a.default not in (None, False, argparse.SUPPRESS):
                assert "default" in a.help, f"{where}: the help does not state the default {a.default!r}"
            checked += 1
    assert checked > 25


def test_minmax_prints_no_third_party_banner(tmp_path, short_motion):
    r = run("solve", short_motion, "--criterion", "minmax", "-o", tmp_path / "r.csv", "-q")
    assert r.returncode == 0, r.stderr
    assert "HiGHS" not in r.stdout + r.stderr and "Copyright" not in r.stdout + r.stderr
    assert r.stderr == ""


def test_models_lists_english_names_and_keeps_the_sources():
    out = run("models", "das4_shoulder").stdout
    assert "deltoid (scapular part) (source: Deltoides (parte escapular))" in out
    assert "supraspinatus (source: Supraespinoso)" in out
    from musclefit import load_model

    p = load_model("das4_shoulder").parameters()
    assert p.loc["delt_scap_1", "part"] == "deltoid (scapular part)"
    assert p.loc["delt_scap_1", "source_part"] == "Deltoides (parte escapular)"


def test_summary_says_what_the_times_include(tmp_path, short_motion):
    r = run("solve", short_motion, "-o", tmp_path / "r.csv", "-q")
    assert "solve time:" in r.stdout and "not reading, model loading or start-up" in r.stdout
    assert "since the command started" in r.stdout
    total = float(r.stdout.split("total time: ")[1].split()[0])
    solve = float(r.stdout.split("solve time: ")[1].split()[0])
    assert total > solve > 0


def test_solve_imports_neither_pandas_nor_cvxpy(tmp_path):
    """Start-up is part of what a user times: a `musclefit solve` of a CSV motion with
    infeasible frames (seed 001's weak set at 2 kg: the fallback is configured, the gap and
    the diagnosis run) to a CSV imports neither pandas (0.35 s: the rows are written from
    numpy) nor cvxpy (1.4 s, unless a fallback is used)."""
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX21.csv")[100:130:3]
    f = tmp_path / "m.csv"
    write_motion_csv(mo, f)
    r = _solve_in_child([str(f), "-o", str(tmp_path / "r.csv"), "-q", "--model", "das4_shoulder_barrientos2005",
                         "--accept-unsolved"], ("pandas", "cvxpy"))
    assert "infeasible: 0" not in r.stdout, r.stdout     # the infeasible path ran
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout


def _solve_in_child(args, modules):
    """``musclefit solve ARGS`` in a fresh interpreter; its stdout ends with which of
    ``modules`` it imported."""
    code = ("import sys, runpy; sys.argv = ['musclefit', 'solve'] + sys.argv[2:]\n"
            "try:\n    runpy.run_module('musclefit.cli', run_name='__main__')\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "print(sorted(m for m in sys.argv[1].split(',') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code, ",".join(modules), *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    return r


def test_solve_of_a_trc_imports_neither_pandas_nor_scipy_spatial(tmp_path):
    """The default path of a landmark file (marker placement, IK, the IK columns in the
    results) imports neither pandas nor scipy.spatial (0.36 and 0.5 s of start-up)."""
    trc = REPO / "datasets" / "sources" / "seth2019" / "markers" / "SHRUG01.trc"
    r = _solve_in_child([str(trc), "-o", str(tmp_path / "r.csv"), "-q"], ("pandas", "scipy.spatial", "cvxpy"))
    assert "girdle ik" in r.stdout and "landmark IK: markers placed on SHRUG01.trc" in r.stdout, r.stdout
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout


def test_a_command_builds_only_its_own_parser_and_the_same_one():
    """`musclefit solve ...` builds the parser without the batch, IK and report modules'
    subcommands (0.1 s of start-up); every command's parser is the same either way, and
    the two command lists together are every subcommand."""
    def subs(p):
        return next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction").choices

    full = subs(cli.build_parser())
    assert set(full) == cli._LIGHT_COMMANDS | set(cli._OWN_MODULE_COMMANDS)
    for name in full:
        part = subs(cli.build_parser(name))
        assert name in part
        assert part[name].format_help() == full[name].format_help()
    assert "batch" not in subs(cli.build_parser("solve"))
    assert cli._command_of(["solve", "x.csv", "-q"]) == "solve" and cli._command_of(["--version"]) is None
    assert cli._command_of(["slove", "x.csv"]) is None      # a typo gets the full parser's error
