"""Long motions streamed: kinematics a chunk at a time, rows written as they are solved,
the same numbers and files as a run held in memory, and what an interruption keeps."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import musclefit
from musclefit import kinematics, pipeline
from musclefit.motion import read_motion
from musclefit.results import read_results

from conftest import REPO

ABD01 = REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv"


@pytest.fixture(scope="module")
def motion():
    return read_motion(ABD01)[::40]  # 28 frames across the whole raise


@pytest.fixture(scope="module")
def whole(model, motion):
    return musclefit.solve_motion(model, motion)


def _same(a: pd.DataFrame, b: pd.DataFrame, atol=1e-9):
    assert list(a.columns) == list(b.columns)
    assert (a["status"].to_numpy() == b["status"].to_numpy()).all()
    assert (a["note"].to_numpy() == b["note"].to_numpy()).all()
    num = [c for c in a.columns if c not in ("status", "note")]
    np.testing.assert_allclose(a[num].to_numpy(float), b[num].to_numpy(float), rtol=0, atol=atol, equal_nan=True)


def test_chunked_kinematics_give_the_frames_of_the_whole(model, motion, monkeypatch):
    whole = kinematics.motion_kinematics(model, motion)
    parts = list(kinematics.iter_kinematics(model, motion, chunk=5))
    assert [a for a, _ in parts] == list(range(0, motion.n_frames, 5))
    R = np.concatenate([k.frames.R for _, k in parts])
    np.testing.assert_array_equal(R, whole.frames.R)
    np.testing.assert_array_equal(np.concatenate([k.posture for _, k in parts]), whole.posture)
    assert (np.concatenate([k.flags for _, k in parts]) == whole.flags).all()


def test_a_jump_at_a_chunk_boundary_is_still_flagged(model, motion):
    h = motion.humerus.copy()
    h[10:, 0] += np.radians(120.0)  # the plane of elevation jumps between frames 9 and 10
    bad = motion.with_bones(humerus=h)
    flags = np.concatenate([k.flags for _, k in kinematics.iter_kinematics(model, bad, chunk=10)])
    assert "humerus turned" in flags[10] and not flags[9]


def test_a_streamed_run_equals_the_run_in_memory(model, motion, whole, monkeypatch):
    monkeypatch.setattr(pipeline, "KIN_CHUNK", 9)
    monkeypatch.setattr(pipeline, "FLUSH", 4)
    sizes = []
    meta = pipeline.run_motion(model, motion, lambda t: sizes.append(t), criterion="activation2")
    assert max(len(t) for t in sizes) <= 4 and sum(len(t) for t in sizes) == motion.n_frames
    _same(pd.concat(sizes, ignore_index=True), whole.table)
    assert meta["frames"] == motion.n_frames and meta["girdle"] == whole.metadata["girdle"]
    assert meta["hand_load_kg"] == whole.metadata["hand_load_kg"]


@pytest.mark.parametrize("ext", ["csv", "parquet", "sto"])
def test_the_streamed_file_equals_the_written_results(model, motion, whole, tmp_path, monkeypatch, ext):
    monkeypatch.setattr(pipeline, "KIN_CHUNK", 11)
    monkeypatch.setattr(pipeline, "FLUSH", 5)
    path, stats, meta = pipeline.solve_motion_to_file(model, motion, tmp_path / f"s.{ext}")
    ref = whole.write(tmp_path / f"w.{ext}")
    a, b = read_results(path), read_results(ref)
    _same(a.table, b.table)
    assert stats.n == motion.n_frames and stats.solved == whole.n_solved
    assert stats.lines(meta).splitlines()[3:] == whole.summary(model).splitlines()[3:]  # all but the times
    assert not list(tmp_path.glob(".*tmp*"))


def test_an_error_mid_run_keeps_the_frames_solved(model, motion, tmp_path, monkeypatch):
    real = pipeline.iter_solve

    def failing(*a, **k):
        for i, r in real(*a, **k):
            yield i, r
            if i == 2:
                raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "KIN_CHUNK", 6)
    monkeypatch.setattr(pipeline, "iter_solve", failing)  # the second chunk stops at its third frame
    calls = {"n": 0}

    def once(*a, **k):
        calls["n"] += 1
        return (real if calls["n"] == 1 else failing)(*a, **k)

    monkeypatch.setattr(pipeline, "iter_solve", once)
    state = pipeline.RunState()
    with pytest.raises(KeyboardInterrupt):
        pipeline.solve_motion_to_file(model, motion, tmp_path / "r.csv", state=state)
    assert not (tmp_path / "r.csv").exists()
    part = read_results(state.partial_path)
    assert len(part.table) == 9 and state.done == 9 and part.metadata["partial"] is True
    assert part.metadata["frames_done"] == 9 and part.metadata["frames_total"] == motion.n_frames
    assert part.table["humerus.elevation"].notna().all() and part.table["force.delt_scap_1"].notna().all()
    np.testing.assert_allclose(part.table["time"], motion.time[:9])


def test_a_dead_writers_sto_body_is_cleaned(model, motion, tmp_path):
    import subprocess
    import sys

    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout)
    stale = [tmp_path / f".r.sto.tmp{dead}", tmp_path / f".r.sto.tmp{dead}body"]
    for s in stale:
        s.write_text("half")
    pipeline.solve_motion_to_file(model, motion[:3], tmp_path / "r.sto")
    assert not any(s.exists() for s in stale) and read_results(tmp_path / "r.sto").n_frames == 3


def test_rows_without_pandas_write_the_same_csv_and_summary(tmp_path):
    """The streamed CSV is written from numpy rows (ResultRows) without pandas; the same
    rows through the pandas table give the same bytes and the same summary, on a run with
    infeasible frames (empty cells, notes with commas and semicolons) and the passive columns."""
    from musclefit.results import ResultRows, ResultsWriter, SummaryStats

    weak = musclefit.load_model("das4_shoulder_barrientos2005")
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX21.csv")[80:200:6]
    chunks = []
    pipeline.run_motion(weak, mo, chunks.append, passive=True, raw_rows=True)
    assert all(isinstance(c, ResultRows) for c in chunks)
    status = np.concatenate([c.status for c in chunks])
    assert {"optimal", "infeasible"} <= set(status)
    paths = []
    stats = []
    for how in ("rows", "pandas"):
        p = tmp_path / f"{how}.csv"
        s = SummaryStats(weak)
        with ResultsWriter(p) as w:
            for c in chunks:
                t = c if how == "rows" else c.to_pandas()
                w.append(t)
                s.update(t)
            w.finish({"how": how})
        paths.append(p)
        stats.append(s)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert stats[0].lines({}) == stats[1].lines({})
    back = read_results(paths[0]).table
    assert any("," in n for n in back["note"].dropna()) and back["force.delt_scap_1"].isna().any()
