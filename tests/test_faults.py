"""Faults a hostile user meets: outputs that must not be replaced, interruptions at any point,
input that is valid text but not what it claims, and the last net against tracebacks."""
from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from musclefit import cli
from musclefit.errors import MotionDataError, MusclefitError
from musclefit.motion import read_motion, write_motion_csv
from musclefit.results import read_results, sidecar_path

from conftest import REPO

ABD01 = REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv"


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    p = tmp_path_factory.mktemp("m") / "short.csv"
    write_motion_csv(read_motion(ABD01)[::50], p)  # 22 frames
    return p


def run(*args):
    return subprocess.run([sys.executable, "-m", "musclefit.cli", *map(str, args)], capture_output=True, text=True)


# --------------------------------------------------------------------------- outputs
def test_an_existing_file_that_is_not_results_is_never_replaced(tmp_path, short):
    for name, content in (("notes.csv", "a,b\n1,2\n"), ("data.parquet", "not parquet"), ("x.sto", "hello\n")):
        out = tmp_path / name
        out.write_text(content)
        r = run("solve", short, "-o", out, "-q")
        assert r.returncode == 2 and "is not a musclefit results file" in r.stderr, r.stderr
        assert out.read_text() == content
    out = tmp_path / "notes.csv"
    r = run("solve", short, "-o", out, "-q", "--force")
    assert r.returncode == 0 and read_results(out).n_frames == 22
    r = run("solve", short, "-o", out, "-q")  # now it is musclefit's own: replaced without --force
    assert r.returncode == 0


def test_a_foreign_sidecar_is_not_replaced(tmp_path, short):
    out = tmp_path / "r.csv"
    side = sidecar_path(out)
    side.write_text('{"mine": true}\n')
    r = run("solve", short, "-o", out, "-q")
    assert r.returncode == 2 and "r.csv.json" in r.stderr and side.read_text() == '{"mine": true}\n'


def test_writers_refuse_the_wrong_extension(tmp_path, model, short):
    import musclefit

    res = musclefit.solve_motion(model, read_motion(short)[:3])
    with pytest.raises(MusclefitError, match=r"x\.csv: to_parquet writes a \.parquet file"):
        res.to_parquet(tmp_path / "x.csv")
    assert not (tmp_path / "x.csv").exists()


def test_temporaries_of_a_dead_writer_are_cleaned(tmp_path, short):
    out = tmp_path / "r.csv"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".r.csv.tmp{int(dead.stdout)}"
    stale.write_text("half a file")
    mine = tmp_path / f".r.csv.tmp{os.getpid()}"  # a live process's temporary is left alone
    mine.write_text("in progress")
    assert run("solve", short, "-o", out, "-q").returncode == 0
    assert not stale.exists() and mine.exists()


# --------------------------------------------------------------------------- interruption
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_solving_keeps_every_solved_frame(tmp_path, short, monkeypatch, sig):
    import musclefit.pipeline as pl

    real = pl.iter_solve

    def interrupted(*a, **k):
        for i, r in real(*a, **k):
            yield i, r
            if i == 6:
                os.kill(os.getpid(), sig)

    monkeypatch.setattr(pl, "iter_solve", interrupted)
    out = tmp_path / "r.csv"
    assert cli.main(["solve", str(short), "-o", str(out), "-q"]) == 130
    assert not out.exists()
    part = read_results(tmp_path / "r.partial.csv")
    t = part.table
    assert part.metadata["partial"] is True and len(t) == 7 and part.metadata["frames_total"] == 22
    # the full columns: posture, girdle, gaps are there, not NaN
    for c in ("humerus.elevation", "scapula.x", "st.ts.gap", "force.delt_scap_1"):
        assert t[c].notna().all(), c
    assert part.metadata["criterion"] == "activation2" and "requested" in part.metadata


def test_a_signal_during_the_final_write_waits_for_a_complete_file(tmp_path, short, monkeypatch):
    import musclefit.results as rs

    real = rs.ResultsWriter.finish

    def write_and_get_interrupted(self, *a, **k):
        os.kill(os.getpid(), signal.SIGINT)  # arrives mid-write
        return real(self, *a, **k)

    monkeypatch.setattr(rs.ResultsWriter, "finish", write_and_get_interrupted)
    out = tmp_path / "r.csv"
    assert cli.main(["solve", str(short), "-o", str(out), "-q"]) == 130
    res = read_results(out)  # complete, with its sidecar
    assert res.n_frames == 22 and res.metadata["frames"] == 22
    assert not list(tmp_path.glob(".*tmp*"))


# --------------------------------------------------------------------------- input
@pytest.mark.parametrize("cell, message", [
    ("1_0.5", "is not a number"), ("\uff11\uff12", "is not a number"), ("infinity", "is not a number"),
    ("0x1A", "is not a number"), ("1,5", "cells"),
])
def test_number_cells_parse_strictly(tmp_path, cell, message):
    p = tmp_path / "m.csv"
    p.write_text(f"time,humerus.y,humerus.x,humerus.yy\n0,0,-10,0\n0.01,{cell},-20,0\n", encoding="utf-8")
    with pytest.raises(MotionDataError, match=message):
        read_motion(p)


def test_binary_and_cut_files(tmp_path):
    b = tmp_path / "b.csv"
    b.write_bytes(b"time,humerus.y,humerus.x,humerus.yy\n0,\xff,1,2\n")
    with pytest.raises(MotionDataError, match=r"b\.csv: line 2: byte 0xff is not UTF-8"):
        read_motion(b)
    cut = tmp_path / "cut.trc"
    src = (REPO / "datasets" / "sources" / "seth2019" / "markers" / "ABD01.trc").read_text()
    cut.write_text(src.rstrip("\n")[:-2])  # cut inside the last number
    with pytest.raises(MotionDataError, match=r"cut\.trc: line \d+: the file ends inside its last number"):
        read_motion(cut)
    whole = tmp_path / "whole.trc"
    whole.write_text(src.rstrip("\n"))  # complete, only the final line end missing (as the shipped ABD03)
    assert read_motion(whole).n_frames == read_motion(REPO / "datasets" / "sources" / "seth2019" / "markers"
                                                      / "ABD01.trc").n_frames


def test_a_folder_as_the_model_or_the_motion(tmp_path, short):
    r = run("solve", short, "--model", tmp_path, "-o", tmp_path / "r.csv", "-q")
    assert r.returncode == 2 and "is a folder" in r.stderr and "Traceback" not in r.stderr
    r = run("solve", tmp_path, "-o", tmp_path / "r.csv", "-q")
    assert r.returncode == 2 and "is a folder" in r.stderr


@pytest.mark.parametrize("name", ["out", "out.csv"])
def test_a_folder_as_the_results_file_is_named_so(tmp_path, short, name):
    """-o a folder, with no suffix or one of a format: said to be a folder (not an unknown format)."""
    d = tmp_path / name
    d.mkdir()
    r = run("solve", short, "-o", d, "-q")
    assert r.returncode == 2 and f"{d}: is a folder; -o names the results file" in r.stderr
    assert "Traceback" not in r.stderr and list(d.iterdir()) == []


def test_epoch_time_is_uniform_for_dynamic_mode(tmp_path, model):
    import musclefit

    mo = read_motion(ABD01)[:300]
    p = tmp_path / "epoch.csv"
    df = mo.to_dataframe()
    df["time"] = 1734370000.0 + np.arange(len(df)) * 0.01
    from musclefit.motion import Motion

    m2 = Motion(time=df["time"].to_numpy(), clavicle=mo.clavicle, scapula=mo.scapula, humerus=mo.humerus,
                elbow_flexion=mo.elbow_flexion, hand_load_kg=mo.hand_load_kg, source=str(p))
    res = musclefit.solve_motion(model, m2, mode="dynamic")
    assert res.n_solved == res.n_frames


def test_the_last_net_catches_a_bug_without_a_traceback(monkeypatch, capsys, short, tmp_path):
    import musclefit.pipeline as pl

    def boom(*a, **k):
        raise ZeroDivisionError("simulated bug")

    monkeypatch.setattr(pl, "run_motion", boom)
    code = cli.main(["solve", str(short), "-o", str(tmp_path / "r.csv"), "-q"])
    err = capsys.readouterr().err
    assert code == 3 and "internal error: ZeroDivisionError: simulated bug" in err and "Traceback" not in err


# --------------------------------------------------------------------------- property-based readers
_columns = ("time", "humerus.y", "humerus.x", "humerus.yy")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400))
def test_arbitrary_bytes_raise_only_musclefit_errors(tmp_path, data):
    for ext in (".csv", ".mot", ".trc"):
        p = tmp_path / f"x{ext}"
        p.write_bytes(data)
        try:
            read_motion(p)
        except MusclefitError:
            pass


_angle = st.floats(min_value=-170, max_value=170, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.tuples(_angle, st.floats(-150, -5), _angle), min_size=1, max_size=30))
def test_valid_tables_round_trip_exactly(tmp_path, rows):
    from musclefit.motion import Motion

    # a first row that no radian reading fits: the values hypothesis draws can all be
    # within +-6.28 (e.g. one row (0, -5, 0)), which the reader rightly takes for radians
    rows = [(30.0, -90.0, 45.0)] + rows
    hum = np.radians(np.round(np.array(rows, float), 4))
    m = Motion(time=np.arange(len(rows)) * 0.01, humerus=hum, source="generated")
    p = tmp_path / "m.csv"
    write_motion_csv(m, p)
    back = read_motion(p)
    assert np.array_equal(np.round(np.degrees(back.humerus), 4), np.round(np.degrees(hum), 4))
    assert np.array_equal(back.time, np.round(m.time, 6))


# --------------------------------------------------------------------------- plausibility
def _flagged(model, **change):
    import musclefit

    mo = read_motion(ABD01)[::50]
    return musclefit.solve_motion(model, mo.with_bones(**change) if change else mo)


@pytest.mark.parametrize("what", ["angle", "jump", "elbow"])
def test_implausible_frames_are_flagged_never_silently_optimal(model, what):
    import musclefit
    from musclefit.motion import Motion

    mo = read_motion(ABD01)[::50]
    if what == "angle":
        h = mo.humerus.copy()
        h[3, 0] = np.radians(1e6)
        mo = mo.with_bones(humerus=h)
    elif what == "jump":
        h = mo.humerus.copy()
        h[3, 2] += np.radians(170.0)
        mo = mo.with_bones(humerus=h)
    else:
        mo = Motion(time=mo.time, clavicle=mo.clavicle, scapula=mo.scapula, humerus=mo.humerus,
                    elbow_flexion=np.full(mo.n_frames, np.radians(1e5)), source="x")
    res = musclefit.solve_motion(model, mo)
    t = res.table
    assert t.loc[3, "implausible"] == 1.0 and t.loc[3, "note"].startswith("implausible:")
    assert any("implausible" in line for line in res.metadata["diagnosis"])
    with pytest.raises(MotionDataError, match=r"frame \d+ is implausible: .*--strict"):
        musclefit.solve_motion(model, mo, strict=True)


def test_shipped_trials_are_plausible(model):
    assert _flagged(model).table["implausible"].sum() == 0


def test_library_front_door_checks_types(model):
    import musclefit
    from musclefit.errors import ProblemError

    mo = read_motion(ABD01)[::200]
    with pytest.raises(ProblemError, match="expected a ShoulderModel"):
        musclefit.solve_motion("das4_shoulder", mo)
    with pytest.raises(ProblemError, match="expected a Motion"):
        musclefit.solve_motion(model, str(ABD01))
    with pytest.raises(ProblemError, match=r"unknown criterion 'activation' \(did you mean 'activation3'\?\)"):
        musclefit.solve_motion(model, mo, criterion="activation")
    with pytest.raises(ProblemError, match="did you mean 'rhythm'"):
        musclefit.solve_motion(model, mo, girdle="rythm")
    with pytest.raises(ProblemError, match="give a positive frequency"):
        musclefit.solve_motion(model, mo, mode="dynamic", cutoff_hz=0)
