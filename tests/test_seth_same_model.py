"""musclefit against OpenSim 4.6's StaticOptimization on the same (Seth 2019) model and frames.

OpenSim's side is shipped (``benchmarks/results/seth_opensim_so/``, written by
``benchmarks/seth_opensim_so.py``; rerunning it needs opensim, the slow test below does so on
a few frames). Given OpenSim's per-frame muscle strengths, musclefit's statics on the same
coordinates must give OpenSim's forces within OpenSim's own optimizer tolerance (its default
answer differs from the tight optimum by up to 9 N per muscle and 16 N of GH force); with
musclefit's own force-length curve they differ more, by amounts the benchmark reports.
"""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SO = ROOT / "benchmarks" / "results" / "seth_opensim_so"


def _bench():
    spec = importlib.util.spec_from_file_location("seth_same_model", ROOT / "benchmarks" / "seth_same_model.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def abd21():
    import pandas as pd

    import musclefit

    t = pd.read_csv(SO / "ABD21.csv.gz")
    t = t[t["mode"] == "quasistatic"].iloc[::8].reset_index(drop=True)
    info = json.loads((SO / "ABD21.json").read_text())
    return musclefit.load_model(ROOT / info["model"]), t


def test_given_opensims_strengths_the_forces_are_opensims(abd21):
    model, t = abd21
    b = _bench()
    names = model.element_names
    frames = b._frames(model, t)
    cap = t[[f"capacity.{e}" for e in names]].to_numpy(float)
    r = b._solve(model, frames, strengths=cap)
    ok = t["solved"].to_numpy(bool) & r["ok"]
    assert ok.sum() >= 0.95 * len(t) and r["residual"] < 1e-8
    F_os = t[[f"force.{e}" for e in names]].to_numpy(float)
    c = b._compare(names, r["F"], F_os, r["gh"], t["gh.magnitude"].to_numpy(float), ok)
    assert c["force_rms_N"] < 2.0 and c["force_max_N"] < 12.0, c
    assert c["gh_rms_N"] < 16.0 and c["gh_corr"] > 0.999, c


def test_with_its_own_curves_musclefit_stays_near_opensim(abd21):
    """De Groote's force-length curve against Millard's: a few N RMS, the GH peak within 5 %."""
    model, t = abd21
    b = _bench()
    names = model.element_names
    r = b._solve(model, b._frames(model, t))
    ok = t["solved"].to_numpy(bool) & r["ok"]
    c = b._compare(names, r["F"], t[[f"force.{e}" for e in names]].to_numpy(float), r["gh"],
                   t["gh.magnitude"].to_numpy(float), ok)
    assert c["force_rms_N"] < 12.0 and c["force_corr"] > 0.98, c
    assert abs(c["gh_peak_N"] / c["gh_peak_opensim_N"] - 1) < 0.05, c
    # without OpenSim's 1 % minimum activation the co-contraction goes and GH drops by ~90 N
    r0 = b._solve(model, b._frames(model, t), min_activation=0.0)
    assert np.nanmean(r0["gh"][ok] - r["gh"][ok]) < -50.0


@pytest.mark.slow
def test_the_shipped_opensim_results_are_what_opensim_gives(tmp_path):
    """Rerun OpenSim's side on 4 frames of ABD21 and find the shipped numbers."""
    import pandas as pd

    probe = subprocess.run([sys.executable, "-c", "import opensim"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("opensim is not installed (optional extra)")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "seth_opensim_so.py"), "--trials", "ABD21",
                        "--frames", "4", "--first-frame", "300", "--modes", "quasistatic", "--tight-frames", "0",
                        "--default-frames", "0", "--out", str(out), "--md", str(tmp_path / "x.md"),
                        "--work", str(tmp_path / "work")], capture_output=True, text=True, timeout=1200, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    new = pd.read_csv(out / "ABD21.csv.gz")
    old = pd.read_csv(SO / "ABD21.csv.gz")
    old = old[(old["mode"] == "quasistatic") & old["frame"].isin(new["frame"])]
    cols = [c for c in new.columns if c.startswith("force.")] + ["gh.magnitude"]
    diff = np.abs(new.set_index("frame")[cols] - old.set_index("frame")[cols]).to_numpy()
    assert len(new) == 4 and diff.max() < 1.0, diff.max()
