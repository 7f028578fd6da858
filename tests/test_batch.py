"""``musclefit batch`` (musclefit.batch): the dataset equals one-by-one solves, faults, resume, bad input.

The cluster tests use short motions (every 40th frame of four shipped trials, 12-28 frames
each) and a Dask LocalCluster of 2 single-threaded worker processes, shared by the tests of
this module (one start-up); one test starts its own through ``workers=2``, the default path.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from distributed.diagnostics.plugin import WorkerPlugin

import musclefit
from musclefit import batch as mb
from musclefit.errors import MusclefitError

REPO = Path(__file__).resolve().parents[1]
SETH = REPO / "datasets" / "motion" / "seth2019"
TRIALS = ("ABD01", "FLX01", "ABD21", "SHRUG01")


def _write_short(src: Path, dst: Path, step: int = 40) -> Path:
    from musclefit.motion import write_motion_csv

    write_motion_csv(musclefit.read_motion(src)[::step], dst)
    return dst


@pytest.fixture(scope="module")
def motions(tmp_path_factory):
    d = tmp_path_factory.mktemp("motions")
    for n in TRIALS:
        _write_short(SETH / f"{n}.csv", d / f"{n}.csv")
    return d


def _manifest(folder: Path, rows: list[str], name: str = "trials.csv") -> Path:
    m = folder / name
    m.write_text("motion,subject,trial,body_mass_kg\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return m


def _rows(motions: Path, folder: Path, trials=TRIALS) -> list[str]:
    """Manifest rows of ``trials`` for a manifest in ``folder``: motion paths relative to it."""
    return [f"{os.path.relpath(motions / (n + '.csv'), folder)},S{1 + i % 2},{n},{70 + i}"
            for i, n in enumerate(trials)]


@pytest.fixture(scope="module")
def reference(motions):
    """One-by-one solve_motion of every short trial, in this process."""
    model = musclefit.load_model()
    return {n: musclefit.solve_motion(model, musclefit.read_motion(motions / f"{n}.csv")).table for n in TRIALS}


@pytest.fixture(scope="module")
def cluster():
    import logging

    import dask
    from distributed import Client, LocalCluster

    # as musclefit.batch starts its own: without Dask's MALLOC_TRIM_THRESHOLD_, which it would
    # also leave in this process's environment for every later subprocess of the test run
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                         silence_logs=logging.CRITICAL)
    client = Client(c, set_as_default=False)
    yield c, client
    client.close()
    c.close()


def _assert_same(dataset, subject: str, trial: str, ref) -> None:
    """Every column of the one-by-one table, numbers bit for bit (NaN where it has NaN)."""
    got = dataset[(dataset["subject"] == subject) & (dataset["trial"] == trial)].reset_index(drop=True)
    assert len(got) == len(ref) > 0
    for c in ref.columns:
        a, b = got[c].to_numpy(), ref[c].to_numpy()
        if ref[c].dtype.kind == "f":
            assert a.dtype == np.float64 and np.array_equal(a, b, equal_nan=True), c
        else:
            assert [str(x) for x in a] == [str(x) for x in b], c


def _read(outdir):
    import pandas as pd

    return pd.read_parquet(outdir)


def _parts(outdir: Path) -> list[Path]:
    return sorted(p for p in outdir.rglob("*") if p.is_file() and "=" in str(p.parent))


# --------------------------------------------------------------------------- cluster tests
@pytest.mark.slow
def test_local_cluster_dataset_equals_one_by_one_solves(tmp_path, motions, reference):
    import pyarrow.dataset as ds

    m = _manifest(motions.parent, _rows(motions, motions.parent), "all.csv")
    out = tmp_path / "out"
    s = mb.solve_batch(m, out, workers=2)
    assert list(s["outcome"]) == ["done"] * 4 and s.attrs["workers"] == 2
    d = _read(out)
    for i, n in enumerate(TRIALS):
        _assert_same(d, f"S{1 + i % 2}", n, reference[n])
    assert set(d["subject"].astype(str)) == {"S1", "S2"} and "time" in d.columns
    # one file a trial, nothing else but the marker and the summary
    assert [p.relative_to(out).as_posix() for p in _parts(out)] == sorted(
        f"subject=S{1 + i % 2}/trial={n}/part-0.parquet" for i, n in enumerate(TRIALS))
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == ["_musclefit_dataset.json", "_summary.csv"]
    # pyarrow datasets, with string partitions or hive's own inference
    t = mb.open_dataset(out).to_table()
    assert t.num_rows == len(d) and str(t.schema.field("subject").type) == "string"
    assert ds.dataset(out, format="parquet", partitioning="hive").to_table().num_rows == len(d)
    import duckdb  # in the test extra: the dataset must open in DuckDB too

    n = duckdb.sql(f"select count(*) from read_parquet('{out}/**/*.parquet', hive_partitioning=true)").fetchall()[0]
    assert n[0] == len(d)
    # the summary: one row a trial, counts and peaks as in the table, the key
    import pandas as pd

    csv = pd.read_csv(out / "_summary.csv")
    assert len(csv) == 4 and set(csv["outcome"]) == {"done"}
    row = csv[csv["trial"] == "ABD01"].iloc[0]
    ref = reference["ABD01"]
    assert row["frames"] == len(ref) and row["solved"] == (ref["status"] == "optimal").sum()
    assert row["peak_gh_force_N"] == ref["gh.magnitude"].max() and len(row["key"]) == 64
    assert row["body_mass_kg"] == 70
    # the metadata of each trial, in its Parquet footer
    meta = mb.trial_metadata(out, "S1", "ABD01")
    assert meta["batch"]["key"] == row["key"] and meta["results"]["criterion"] == "activation2"
    assert meta["results"]["frames"] == len(ref) and meta["batch"]["body_mass_kg"] == 70.0
    back = musclefit.read_results(mb.partition_path(out, "S1", "ABD01"))
    assert back.metadata["subject"] == "S1" and len(back.table) == len(ref)


class _KillOnce(WorkerPlugin):
    """Worker plugin: the first time the task of ``trial`` starts executing, kill the worker
    process (SIGKILL) 50 ms later, mid-trial, and leave a marker file saying so."""

    name = "musclefit-test-kill-once"

    def __init__(self, marker: str, trial: str, partition: str):
        self.marker, self.trial, self.partition = marker, trial, partition

    def setup(self, worker):
        pass

    def teardown(self, worker):
        pass

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing" and f"-{self.trial}-" in str(key) and not os.path.exists(self.marker):
            def kill():
                with open(self.marker, "w") as fh:
                    json.dump(dict(pid=os.getpid(), partition_existed=os.path.exists(self.partition)), fh)
                os.kill(os.getpid(), signal.SIGKILL)

            threading.Timer(0.05, kill).start()


@pytest.mark.slow
def test_a_worker_killed_mid_trial_loses_nothing(tmp_path, motions, reference, cluster):
    import cloudpickle

    c, client = cluster
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the plugin class goes to the workers by value
    out = tmp_path / "out"
    marker = tmp_path / "killed.json"
    client.register_plugin(_KillOnce(str(marker), "ABD01", str(mb.partition_path(out, "S1", "ABD01"))))
    try:
        s = mb.solve_batch(_manifest(tmp_path, _rows(motions, tmp_path), "kill.csv"), out,
                           scheduler=c.scheduler_address)
    finally:
        client.unregister_worker_plugin(_KillOnce.name)
    killed = json.loads(marker.read_text())
    assert killed["partition_existed"] is False  # killed mid-trial, before its partition was written
    assert list(s["outcome"]) == ["done"] * 4
    d = _read(out)
    for i, n in enumerate(TRIALS):
        _assert_same(d, f"S{1 + i % 2}", n, reference[n])
    assert mb.trial_metadata(out, "S1", "ABD01")["batch"]["worker_pid"] != killed["pid"]  # redone elsewhere
    assert len(_parts(out)) == 4 and not list(out.rglob("*.tmp"))  # no partial, no duplicate, no temporary


@pytest.mark.slow
def test_a_corrupt_trial_fails_alone_and_is_reported(tmp_path, motions, reference, cluster, capsys):
    c, _ = cluster
    bad = tmp_path / "BAD.csv"
    lines = (motions / "FLX01.csv").read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if not ln.startswith("#")) + 3  # the third frame
    cells = lines[k].split(",")
    cells[4] = "nan"
    lines[k] = ",".join(cells)
    bad.write_text("\n".join(lines) + "\n")
    m = _manifest(tmp_path, _rows(motions, tmp_path, ("ABD01", "ABD21")) + ["BAD.csv,S3,BAD,"])
    out = tmp_path / "out"
    args = _parse(["batch", str(m), "-o", str(out), "--scheduler", c.scheduler_address, "-q"])
    assert mb.batch_command(args) == 1  # a failed trial: exit status 1
    printed = capsys.readouterr().out
    s = __import__("pandas").read_csv(out / "_summary.csv", keep_default_na=False)
    err = s.loc[s["trial"] == "BAD"].iloc[0]
    assert err["outcome"] == "error" and str(bad) in err["error"] and f"line {k + 1}" in err["error"]
    assert "S3/BAD: " in printed and "1 with an error" in printed
    assert not mb.partition_path(out, "S3", "BAD").parent.exists()
    d = _read(out)
    _assert_same(d, "S1", "ABD01", reference["ABD01"])
    _assert_same(d, "S2", "ABD21", reference["ABD21"])


@pytest.mark.slow
def test_resume_skips_unchanged_trials_and_redoes_a_changed_one(tmp_path, motions, cluster):
    import shutil

    c, _ = cluster
    mine = tmp_path / "motions"
    shutil.copytree(motions, mine)
    m = _manifest(tmp_path, _rows(mine, tmp_path))
    out = tmp_path / "out"
    first = mb.solve_batch(m, out, scheduler=c.scheduler_address)
    assert (first["outcome"] == "done").sum() == 4
    stamps = {p: p.stat().st_mtime_ns for p in _parts(out)}

    again = mb.solve_batch(m, out, scheduler=c.scheduler_address)
    assert (again["outcome"] == "done").sum() == 0 and (again["outcome"] == "unchanged").sum() == 4
    assert again.attrs["workers"] == 0  # nothing to solve: no cluster contacted
    assert {p: p.stat().st_mtime_ns for p in _parts(out)} == stamps
    assert list(again["key"]) == list(first["key"]) and list(again["frames"]) == list(first["frames"])

    _write_short(SETH / "FLX01.csv", mine / "FLX01.csv", step=30)  # new bytes, more frames
    third = mb.solve_batch(m, out, scheduler=c.scheduler_address)
    assert dict(zip(third["trial"], third["outcome"])) == dict(ABD01="unchanged", FLX01="done", ABD21="unchanged",
                                                               SHRUG01="unchanged")
    ref = musclefit.solve_motion(musclefit.load_model(), musclefit.read_motion(mine / "FLX01.csv")).table
    d = _read(out)
    _assert_same(d, "S2", "FLX01", ref)
    assert len(_parts(out)) == 4
    # a changed option redoes the trials too: the key covers the options
    fourth = mb.solve_batch(m, out, scheduler=c.scheduler_address, criterion="force2")
    assert (fourth["outcome"] == "done").sum() == 4


@pytest.mark.slow
def test_ctrl_c_leaves_complete_trials_and_the_same_command_resumes(tmp_path, cluster):
    c, _ = cluster
    d = tmp_path / "motions"
    d.mkdir()
    for n in ("ABD01", "ABD02", "ABD03", "FLX01", "FLX02", "FLX03"):
        _write_short(SETH / f"{n}.csv", d / f"{n}.csv", step=8)  # about 100 frames each
    out = tmp_path / "out"
    # a command started in a terminal, where Ctrl-C is live: a test run launched in the
    # background (a non-interactive shell's `cmd &`) passes SIGINT down ignored, and Python
    # keeps an ignored SIGINT ignored, so the batch would run to its end
    code = ("import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "import sys, argparse\nfrom musclefit import batch\n"
            "p = argparse.ArgumentParser(); s = p.add_subparsers(); batch.add_parser(s)\n"
            "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))\n")
    cmd = [sys.executable, "-c", code, "batch", str(d), "-o", str(out), "--workers", "1", "-q"]
    p = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not list(out.glob("subject=*/trial=*/part-0.parquet")) and time.time() - t0 < 60 and p.poll() is None:
        time.sleep(0.05)
    waited = time.time() - t0
    os.killpg(p.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole process group
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, f"after {waited:.1f} s: {stderr}\n{stdout}"
    assert "interrupted: " in stderr and "run the same command again to resume" in stderr
    assert "Traceback" not in stderr and "Traceback" not in stdout
    done = _parts(out)
    assert 1 <= len(done) < 6 and not list(out.rglob("*.tmp"))
    import pandas as pd

    s = pd.read_csv(out / "_summary.csv")
    assert (s["outcome"] == "done").sum() == len(done) and (s["outcome"] == "not run").sum() == 6 - len(done)
    for f in done:  # each one complete
        assert len(pd.read_parquet(f)) == s.loc[s["trial"] == f.parent.name[6:], "frames"].iloc[0]
    again = mb.solve_batch(d, out, scheduler=c.scheduler_address)
    assert (again["outcome"] == "unchanged").sum() == len(done) and (again["outcome"] == "done").sum() == 6 - len(done)
    assert len(_parts(out)) == 6


# --------------------------------------------------------------------------- bad input: nothing solved, nothing written
def _parse(argv):
    p = argparse.ArgumentParser(prog="musclefit")
    sub = p.add_subparsers(dest="command")
    mb.add_parser(sub)
    return p.parse_args(argv)


def _refused(tmp_path, manifest, message, **kw):
    out = tmp_path / "out"
    with pytest.raises(MusclefitError) as e:
        mb.solve_batch(manifest, out, **kw)
    assert str(e.value) == message
    assert not out.exists()


def test_a_manifest_without_a_required_column(tmp_path, motions):
    m = tmp_path / "m.csv"
    m.write_text(f"motion,trial\n{motions / 'ABD01.csv'},a\n")
    _refused(tmp_path, m, f"{m}: the manifest has no 'subject' column (its columns: motion, trial); add a 'subject' "
                          "column with the id of each trial's subject")


def test_an_unknown_option_column_gets_the_nearest_name(tmp_path, motions):
    m = tmp_path / "m.csv"
    m.write_text(f"motion,subject,critrion\n{motions / 'ABD01.csv'},S1,force2\n")
    _refused(tmp_path, m, f"{m}: unknown column 'critrion' (did you mean 'criterion'?); the columns are motion, "
                          "subject, trial, body_mass_kg, model, elements, criterion, backend, mode, girdle, "
                          "gh_constraint, conoid, reserves, passive, cutoff_hz, hand_load_kg")
    _refused(tmp_path, _manifest(tmp_path, _rows(motions, tmp_path)),
             "solve_batch: unknown option 'gh_constriant' (did you mean 'gh_constraint'?); the options are model, "
             "elements, criterion, backend, mode, girdle, gh_constraint, conoid, reserves, passive, cutoff_hz, "
             "hand_load_kg", gh_constriant=False)


def test_a_bad_option_value_names_its_row(tmp_path, motions):
    m = tmp_path / "m.csv"
    m.write_text(f"motion,subject,criterion\n{motions / 'ABD01.csv'},S1,\n{motions / 'ABD21.csv'},S1,activaton2\n")
    _refused(tmp_path, m, f"{m}, row 2 (line 3): criterion 'activaton2' is not one of activation2, stress2, force2, "
                          "activation3, minmax (did you mean 'activation2'?)")


def test_a_motion_that_does_not_exist_names_its_row(tmp_path, motions):
    (tmp_path / "ABD01.csv").write_bytes((motions / "ABD01.csv").read_bytes())
    m = _manifest(tmp_path, ["ABD01.csv,S1,,", "data/nope.csv,S1,,"])
    _refused(tmp_path, m, f"{m}, row 2 (line 3): motion file 'data/nope.csv' does not exist (looked for "
                          f"{tmp_path / 'data' / 'nope.csv'}); fix the path in the 'motion' column (relative to the "
                          f"manifest's folder {tmp_path})")


def test_two_rows_of_one_trial_are_refused(tmp_path, motions):
    m = _manifest(tmp_path, [f"{motions / 'ABD01.csv'},S1,a,", f"{motions / 'ABD21.csv'},s1,A,"])
    _refused(tmp_path, m, f"{m}, row 2 (line 3): subject 's1' trial 'A' is also row 1 (line 2); give each row its own "
                          "trial id in the 'trial' column")


def test_an_output_folder_that_is_not_a_musclefit_dataset_is_not_touched(tmp_path, motions):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    m = _manifest(tmp_path, _rows(motions, tmp_path))
    with pytest.raises(MusclefitError) as e:
        mb.batch_command(_parse(["batch", str(m), "-o", str(out)]))
    assert str(e.value) == (f"{out}: holds files that are not a musclefit batch dataset (e.g. 'notes.txt') and no "
                            "_musclefit_dataset.json; musclefit does not write into it: give a new or empty folder, "
                            "or a folder written by 'musclefit batch'")
    assert [p.name for p in out.iterdir()] == ["notes.txt"] and (out / "notes.txt").read_text() == "mine"


def test_workers_and_scheduler_together_are_refused(tmp_path, motions):
    _refused(tmp_path, _manifest(tmp_path, _rows(motions, tmp_path)), "give --workers (a local cluster of N "
             "processes) or --scheduler (an existing cluster, its own workers), not both", workers=2,
             scheduler="tcp://x:1")


def test_a_folder_or_glob_gives_one_trial_a_motion_file(tmp_path, motions):
    d = tmp_path / "P07"
    d.mkdir()
    for n in ("ABD01", "FLX01"):
        (d / f"{n}.csv").write_bytes((motions / f"{n}.csv").read_bytes())
    (d / "old_results.csv").write_text("time,status,force.x,gh.x\n0,optimal,1,2\n")  # not a motion: left out
    (d / "notes.txt").write_text("not a motion")
    plan = mb._plan(d, {"criterion": "force2"}, None)
    assert [(t.subject, t.trial, t.options["criterion"]) for t in plan] == [("P07", "ABD01", "force2"),
                                                                          ("P07", "FLX01", "force2")]
    assert [t.trial for t in mb._plan(str(d / "F*.csv"), {}, "S9")] == ["FLX01"]
    assert mb._plan(str(d / "F*.csv"), {}, "S9")[0].subject == "S9"


def test_every_batch_option_states_its_default():
    p = argparse.ArgumentParser(prog="musclefit")
    sub = p.add_subparsers()
    b = mb.add_parser(sub)
    for a in b._actions:
        if isinstance(a, argparse._HelpAction):
            continue
        assert a.help and len(a.help) > 10
        if a.option_strings:
            assert "default" in a.help, a.option_strings


def test_the_key_covers_the_bytes_the_options_and_the_version():
    k = mb.trial_key("a" * 64, "b" * 64, dict(mb.OPTION_DEFAULTS))
    assert k == mb.trial_key("a" * 64, "b" * 64, dict(mb.OPTION_DEFAULTS, model="elsewhere.toml"))
    assert k != mb.trial_key("c" * 64, "b" * 64, dict(mb.OPTION_DEFAULTS))
    assert k != mb.trial_key("a" * 64, "c" * 64, dict(mb.OPTION_DEFAULTS))
    assert k != mb.trial_key("a" * 64, "b" * 64, dict(mb.OPTION_DEFAULTS, reserves=True))
    assert k != mb.trial_key("a" * 64, "b" * 64, dict(mb.OPTION_DEFAULTS), body_mass_kg=70.0)
