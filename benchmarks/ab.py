"""Two versions of musclefit side by side: the same runs, alternating, in one session.

Usage::

    python benchmarks/ab.py --base 71ec0b1                 # that commit against this tree
    python benchmarks/ab.py --base 71ec0b1 --new HEAD --rounds 5 --out DIR --name NAME

This machine is shared: its speed drifts by tens of per cent between runs of
``benchmarks/run.py`` minutes apart (DAQP's own time, unchanged code, 0.05 against 0.09 ms a
frame in two runs a day apart). A change is measured here instead, both versions in turn,
``--rounds`` times, so that the drift falls on both: the ratio of the medians is the change.

Each version runs from its own git worktree (``--base``, ``--new``: commits; ``--new`` "."
is this working tree), as the current folder of its processes (an editable install of this
tree must not serve the other version; each child reports where it imported musclefit from,
and a run from the wrong tree stops the benchmark), with its own model cache folder, in which its geometry is compiled
first (as each version compiles it: a user's runs after the first); then, per round and
version, in fresh processes with one BLAS thread:

- ``e2e``: in one process, per trial and criterion, ``read_motion`` + ``solve_motion`` +
  ``Results.to_csv`` (the median of 3 passes after a 2-frame warm-up), frames/s;
- ``process``: the whole ``musclefit solve <trial>.csv -o results.csv`` process (start-up,
  imports, model load, read, solve, write; bytecode cached), wall seconds;
- ``half infeasible`` (``--infeasible``, default ABD01): ``musclefit solve`` with seed 001's
  parameters and the passive model (``--model das4_shoulder_barrientos2005 --passive``, about
  half the frames infeasible, each confirmed by its gap and diagnosed), the solve step's
  frames/s as the command prints it (building the frames and solving them), as
  ``benchmarks/run.py`` measures its half-infeasible target.

Only the public API is called, so any version since the batched front door runs. Writes
``<out>/<name>.json`` and ``<out>/<name>.md`` (default ``benchmarks/results/ab_latest``).
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
from _bench_common import machine_info, now_utc, single_thread_env  # noqa: E402

MOTIONS = REPO / "datasets" / "motion" / "seth2019"

#: What a child runs for the ``e2e`` measure (public API only; the version's own code).
E2E_CHILD = r"""
import json, sys, time
import musclefit
trial_files, criteria, out = json.loads(sys.argv[1]), sys.argv[2].split(","), sys.argv[3]
model = musclefit.load_model()
res = {"compiled": bool(model.evaluator.compiled), "file": musclefit.__file__, "runs": {}}
for f in trial_files:
    for crit in criteria:
        musclefit.solve_motion(model, musclefit.read_motion(f)[0:2], criterion=crit)
        passes = []
        for _ in range(3):
            t0 = time.perf_counter()
            motion = musclefit.read_motion(f)
            r = musclefit.solve_motion(model, motion, criterion=crit)
            r.to_csv(out, force=True)
            passes.append(time.perf_counter() - t0)
        n = motion.n_frames
        res["runs"][f"{f.rsplit('/', 1)[-1][:-4]}/{crit}"] = dict(
            frames=n, fps=n / sorted(passes)[1], solved=int(r.n_solved))
print(json.dumps(res))
"""


def _worktree(rev: str, where: Path) -> Path:
    """The source tree of ``rev`` ("." is this working tree)."""
    if rev == ".":
        return REPO
    if where.exists():
        subprocess.run(["git", "worktree", "remove", "--force", str(where)], cwd=REPO, capture_output=True)
        shutil.rmtree(where, ignore_errors=True)
    r = subprocess.run(["git", "worktree", "add", "--detach", "--force", str(where), rev], cwd=REPO,
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"ab.py: cannot check out {rev!r}: {r.stderr.strip()}")
    return where


def _env(src: Path, cache: Path, pycache: Path) -> dict:
    env = single_thread_env()
    env["PYTHONPATH"] = str(src)
    env["MUSCLEFIT_CACHE"] = str(cache)
    env["MUSCLEFIT_BACKGROUND_COMPILE"] = "0"
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(pycache)
    return env


def _rev(src: Path) -> str:
    r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=src, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=src, capture_output=True,
                           text=True).stdout.strip()
    return r.stdout.strip() + (" (tree modified)" if dirty else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", help="the commit to compare against (required unless --render)")
    ap.add_argument("--new", default=".", help="the other version: a commit, or '.' for this tree (default)")
    ap.add_argument("--trials", default="ABD01,ABD21")
    ap.add_argument("--criteria", default="activation2,activation3,minmax")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--infeasible", default="ABD01", help="the trial of the half-infeasible measure ('' for none)")
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--name", default="ab_latest")
    ap.add_argument("--render", metavar="JSON", help="only re-make the Markdown report of a saved run")
    a = ap.parse_args(argv)
    if a.render:
        src = Path(a.render)
        src.with_suffix(".md").write_text(render(json.loads(src.read_text())))
        return 0
    if not a.base:
        ap.error("--base is required")
    trials = a.trials.split(",")
    files = [str(MOTIONS / f"{t}.csv") for t in trials]
    for f in files:
        if not Path(f).is_file():
            raise SystemExit(f"ab.py: {f}: no such trial")
    tmp = HERE / "results" / "tmp_ab"
    tmp.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    versions = {}
    for label, rev in (("base", a.base), ("new", a.new)):
        src = _worktree(rev, tmp / f"src_{label}")
        versions[label] = dict(rev=rev, src=src, commit=_rev(src),
                               env=_env(src, tmp / f"cache_{label}", tmp / f"pycache_{label}"))
    info = machine_info()
    weak = "das4_shoulder_barrientos2005"
    models = ["das4_shoulder"] + ([weak] if a.infeasible else [])
    for label, v in versions.items():  # each version's compiled geometry, as its users get it
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", "import musclefit, sys\n"
                            "for name in sys.argv[1:]:\n"
                            "    assert musclefit.load_model(name, compiled=True).evaluator.compiled, name\n"
                            "print(True)", *models], env=v["env"], cwd=v["src"], capture_output=True, text=True)
        v["compile_s"] = time.perf_counter() - t0
        if r.returncode != 0 or r.stdout.strip() != "True":
            raise SystemExit(f"ab.py: the {label} version did not compile its geometry: {r.stderr[-800:]}")
        print(f"[ab] {label} ({v['commit']}): geometry compiled in {v['compile_s']:.0f} s", flush=True)
    e2e = {label: {} for label in versions}
    inf_key = f"{a.infeasible} barrientos2005 + passive (about half infeasible), solve step"
    proc = {label: {t: [] for t in trials} for label in versions}
    for rnd in range(a.rounds):
        for label, v in (versions.items() if rnd % 2 == 0 else reversed(list(versions.items()))):
            r = subprocess.run([sys.executable, "-c", E2E_CHILD, json.dumps(files), a.criteria,
                                str(tmp / f"out_{label}.csv")], env=v["env"], cwd=v["src"], capture_output=True,
                               text=True, timeout=3600)
            if r.returncode != 0:
                raise SystemExit(f"ab.py: the {label} version failed: {r.stderr[-800:]}")
            out = json.loads(r.stdout.strip().splitlines()[-1])
            if not out["compiled"]:
                raise SystemExit(f"ab.py: the {label} version ran without its compiled geometry")
            if not Path(out["file"]).resolve().is_relative_to(Path(v["src"]).resolve()):
                raise SystemExit(f"ab.py: the {label} version imported musclefit from {out['file']}, not from "
                                 f"{v['src']}")
            for key, run in out["runs"].items():
                e2e[label].setdefault(key, []).append(run["fps"])
            for t, f in zip(trials, files):
                cmd = [sys.executable, "-m", "musclefit.cli", "solve", f, "-o", str(tmp / f"cli_{label}.csv"), "-q",
                       "--force"]
                if rnd == 0:
                    subprocess.run(cmd, env=v["env"], cwd=v["src"], capture_output=True)  # writes the bytecode cache
                t0 = time.perf_counter()
                p = subprocess.run(cmd, env=v["env"], cwd=v["src"], capture_output=True, text=True)
                proc[label][t].append(time.perf_counter() - t0)
                if p.returncode != 0:
                    raise SystemExit(f"ab.py: musclefit solve of the {label} version failed: {p.stderr[-800:]}")
            if a.infeasible:
                f = str(MOTIONS / f"{a.infeasible}.csv")
                p = subprocess.run([sys.executable, "-m", "musclefit.cli", "solve", f, "--model", weak, "--passive",
                                    "-o", str(tmp / f"inf_{label}.csv"), "-q", "--accept-unsolved", "--force"],
                                   env=v["env"], cwd=v["src"], capture_output=True, text=True, timeout=3600)
                m = re.search(r"solve time: ([0-9.]+) s \(([0-9.]+) frames/s", p.stdout)
                if p.returncode != 0 or not m:
                    raise SystemExit(f"ab.py: the half-infeasible run of the {label} version failed: "
                                     f"{(p.stderr or p.stdout)[-800:]}")
                e2e[label].setdefault(inf_key, []).append(float(m.group(2)))
        print(f"[ab] round {rnd + 1}/{a.rounds} done", flush=True)
    med = statistics.median
    rows = []
    for key in e2e["new"]:
        b, n = med(e2e["base"][key]), med(e2e["new"][key])
        rows.append(dict(what=f"end to end, {key}", base=b, new=n, unit="frames/s", ratio=n / b))
    for t in trials:
        b, n = med(proc["base"][t]), med(proc["new"][t])
        rows.append(dict(what=f"whole `musclefit solve` process, {t}", base=b, new=n, unit="s", ratio=b / n))
    res = dict(generated=now_utc(), machine=info, rounds=a.rounds, criteria=a.criteria, trials=trials,
               versions={k: dict(rev=v["rev"], commit=v["commit"], compile_s=v["compile_s"]) for k, v in versions.items()},
               e2e=e2e, process=proc, rows=rows, wall_s=time.perf_counter() - t_start)
    out_dir = Path(a.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{a.name}.json").write_text(json.dumps(res, indent=1))
    text = render(res)
    (out_dir / f"{a.name}.md").write_text(text)
    print(text, end="")
    for label, v in versions.items():
        if v["src"] != REPO:
            subprocess.run(["git", "worktree", "remove", "--force", str(v["src"])], cwd=REPO, capture_output=True)
    return 0


def render(res: dict) -> str:
    """The Markdown report of a run's JSON (``--render`` re-makes it from a saved one)."""
    info, v, e2e, proc = res["machine"], res["versions"], res["e2e"], res["process"]
    L = [f"# musclefit A/B: {v['base']['commit']} against {v['new']['commit']}", "",
         f"Run {res['generated']} on {info.get('cpu', '?')} ({info.get('cpus_available', '?')} CPUs available, shared "
         f"with other work), Python {info.get('python', '?')}; one BLAS/OpenMP thread. {res['rounds']} rounds, the two "
         f"versions in turn (the order swapped every round), each in fresh processes with its own model cache, in "
         f"which its geometry was compiled first ({v['base']['compile_s']:.0f} and {v['new']['compile_s']:.0f} s; "
         f"about 0 s: the library was there from an earlier run). Medians over the rounds; 'ratio': how many times "
         f"faster the new version is. Total wall time {res['wall_s']:.0f} s. Generated by `python benchmarks/ab.py`; "
         f"numbers are measured, never typed in.", "",
         "| measure | base | new | unit | ratio (new faster by) | base rounds | new rounds |",
         "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in res["rows"]:
        key = r["what"].split(", ", 1)[1]
        series = (e2e["base"][key], e2e["new"][key]) if r["unit"] == "frames/s" else \
            (proc["base"][key], proc["new"][key])
        fmt = "{:.0f}" if r["unit"] == "frames/s" else "{:.2f}"
        L.append(f"| {r['what']} | {fmt.format(r['base'])} | {fmt.format(r['new'])} | {r['unit']} | "
                 f"{r['ratio']:.2f}x | {' '.join(fmt.format(x) for x in series[0])} | "
                 f"{' '.join(fmt.format(x) for x in series[1])} |")
    L.append("")
    L.append("End to end: `read_motion` + `solve_motion` + `Results.to_csv` in one process, the median of 3 passes "
             "after a 2-frame warm-up (criteria with `backend='auto'`). Process: `musclefit solve <trial>.csv -o "
             "results.csv -q`, bytecode cached, the wall time of the process. Half infeasible: the solve step's "
             "frames/s that `musclefit solve <trial>.csv --model das4_shoulder_barrientos2005 --passive` prints "
             "(building the frames and solving them, each unsolved frame's gap and diagnosis included).")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
