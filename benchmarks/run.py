"""musclefit benchmarks: every backend and criterion, the baselines, OpenSim, scaling.

Usage::

    python benchmarks/run.py            # full run (about 15 min on 2 shared cores)
    python benchmarks/run.py --quick    # smoke run: a few frames per backend (< 1 min)
    musclefit bench [--quick]           # the same

Writes ``<out>/<name>.json`` (every number) and ``<out>/<name>.md`` (the tables), by
default ``benchmarks/results/latest.{json,md}`` (``--quick``: ``quick.{json,md}``).

What is measured, on the default model (das4_shoulder, 103 elements) and the Seth 2019
abduction trials ABD01 (0 kg, 1091 frames) and ABD21 (2 kg, 772 frames):

- model build, cold (empty ``MUSCLEFIT_CACHE``) and cached, in fresh processes;
- per frame, for every installed backend and every criterion it takes: kinematics
  (``frames_from_motion``), geometry (the CasADi ``geometry`` function, mapped over the
  frames), assembly (batch matrices + ``problem_of``) and the solve (``Solver.solve``,
  warm-started from the previous frame), median and 95th percentile;
- accuracy against a tight Clarabel reference on the same frames;
- end to end, file to results file (``read_motion`` -> ``solve_motion`` ->
  ``Results.to_csv``), in fresh processes, with peak memory;
- baselines on the same frames: cvxpy rebuilding the problem every frame, scipy SLSQP,
  OpenSim 4.6 StaticOptimization on the Seth model (subprocess);
- scaling with motion length (streamed in chunks) and with the element set;
- a cProfile of the default path.

Slow combinations run on a subset of frames (runs of consecutive frames spread over the
trial); every row of the tables says on how many frames it was measured.
"""
from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")  # the targets are for one core; must precede numpy

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pstats  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from _bench_common import (TRIALS, accuracy, machine_info, round_floats, run_child, segments,  # noqa: E402
                           stats_ms, violations)

DEFAULT_OUT = Path(__file__).resolve().parent / "results"


class Config:
    """Sizes of one benchmark run (``--quick`` or full)."""

    def __init__(self, quick: bool):
        self.quick = quick
        if quick:
            self.trials = {"ABD01": (2, 3), "ABD21": (1, 3)}   # segments, frames per segment
            self.batch_repeats = 1
            self.trial_frames = 120      # only the first frames of each trial
            self.budget_s = 0.0          # per (backend, criterion, trial): subset only
            self.e2e_budget_s = 0.0
            self.e2e_min_frames = 5
            self.e2e_trials = ("ABD01",)
            self.e2e_default_frames = 5
            self.e2e_warmup = False
            self.e2e_repeats = 1
            self.e2e_processes = 1
            self.cold_builds, self.cached_builds = 1, 1
            self.cvxpy_frames = (1, 3)
            self.slsqp_frames = (1, 2)
            self.opensim_frames = 3
            self.opensim_trials = ("ABD01",)
            self.scaling_lengths = (100,)
            self.scaling_chunk = 50
            self.scaling_api_lengths = (100,)
            self.profile_frames = 5
            self.elements_frames = (1, 3)
            self.single_frame_repeats = 5
            self.compile_geometry = False  # a minute of C compiling; quick uses the user's cache as it is
        else:
            self.trials = {"ABD01": (4, 20), "ABD21": (4, 20)}
            self.batch_repeats = 3
            self.trial_frames = None
            self.budget_s = 8.0
            self.e2e_budget_s = 3.0
            self.e2e_min_frames = 30
            self.e2e_trials = ("ABD01", "ABD21")
            self.e2e_default_frames = None    # the whole trial
            self.e2e_warmup = True
            self.e2e_repeats = 5     # the default path's and the command line's runs: median of 5
            self.e2e_processes = 3   # the default path: the median of 3 processes (each the median of its passes)
            self.cold_builds, self.cached_builds = 2, 3
            self.cvxpy_frames = (4, 20)
            self.slsqp_frames = (2, 4)
            self.opensim_frames = 0      # 0: the whole trial
            self.opensim_trials = ("ABD01", "ABD21")
            self.scaling_lengths = (1000, 10000, 100000)
            self.scaling_chunk = 1000
            self.scaling_api_lengths = (100000,)
            self.profile_frames = 300
            self.elements_frames = (4, 20)
            self.single_frame_repeats = 50
            self.compile_geometry = True

    def as_dict(self):
        return {k: v for k, v in self.__dict__.items()}


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def flat(runs):
    return [i for r in runs for i in r]


# --------------------------------------------------------------------------- build
def bench_build(cfg: Config, keep_cache: Path | None = None) -> dict:
    """Cold (empty cache folder) and cached ``load_model`` in fresh processes.

    ``compiled=False`` rows: the CasADi functions only. Full run, 103 elements, also
    ``compiled=True`` into an empty folder (symbolic build + C code generation + the C
    compiler) and then the default ``load_model()`` from that folder (which picks up the
    compiled library). ``keep_cache``: where that compiled cache is kept for the rest of
    the run.
    """
    out = {}

    def runs(elements, compiled, count, cache):
        old = os.environ.get("MUSCLEFIT_CACHE")
        os.environ["MUSCLEFIT_CACHE"] = str(cache)
        try:
            return [run_child(["build", "--elements", elements, "--compiled", compiled]) for _ in range(count)]
        finally:
            if old is None:
                del os.environ["MUSCLEFIT_CACHE"]
            else:
                os.environ["MUSCLEFIT_CACHE"] = old

    def summary(cold, cached, compiled):
        return dict(n_elements=cold[0]["n_elements"], compiled=compiled,
                    compiled_geometry=cached[-1]["compiled_geometry"],
                    cache_keys=sorted({c.get("cache_key") for c in cold + cached if c.get("cache_key")}),
                    cold_s=[c["load_model_s"] for c in cold], cached_s=[c["load_model_s"] for c in cached],
                    cold_median_s=float(np.median([c["load_model_s"] for c in cold])),
                    cached_median_s=float(np.median([c["load_model_s"] for c in cached])),
                    process_cached_median_s=float(np.median([c["process_wall_s"] for c in cached])))

    for elements in ("all", "shoulder") if not cfg.quick else ("all",):
        cold = []
        for _ in range(cfg.cold_builds):
            cache = Path(tempfile.mkdtemp(prefix="musclefit_bench_cache_"))
            cold += runs(elements, "false", 1, cache)
        cached = runs(elements, "false", cfg.cached_builds, cache)
        shutil.rmtree(cache, ignore_errors=True)
        out[elements] = summary(cold, cached, "no")
        log(f"build {elements}: cold {out[elements]['cold_median_s']:.2f} s, cached "
            f"{out[elements]['cached_median_s']:.3f} s")
    if cfg.compile_geometry:
        cache = keep_cache or Path(tempfile.mkdtemp(prefix="musclefit_bench_cache_"))
        cold = runs("all", "true", 1, cache)
        cached = runs("all", "none", cfg.cached_builds, cache)
        out["all_compiled"] = summary(cold, cached, "compiled=True (cold), default load_model() (cached)")
        log(f"build all with compiled geometry: cold {out['all_compiled']['cold_median_s']:.1f} s, cached "
            f"{out['all_compiled']['cached_median_s']:.3f} s (compiled library used: "
            f"{out['all_compiled']['compiled_geometry']})")
        if keep_cache is None:
            shutil.rmtree(cache, ignore_errors=True)
    return out


# --------------------------------------------------------------------------- per frame
def batch_times(model, motion, repeats: int) -> tuple[dict, object, object]:
    """Kinematics, geometry and batch assembly of a whole trial, repeated; per-frame ms."""
    from musclefit import kinematics, statics

    kin, geo, asm_t = [], [], []
    frames = asm = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        frames, _ = kinematics.frames_from_motion(model, motion)
        t1 = time.perf_counter()
        asm = statics.assemble(model, frames)
        kin.append(t1 - t0)
        geo.append(asm.timings["geometry"])
        asm_t.append(asm.timings["assembly"])
    n = frames.n

    def per(v):
        a = np.asarray(v) / n * 1e3
        return dict(median_ms=float(np.median(a)), max_ms=float(np.max(a)), repeats=len(v))

    return dict(frames=n, kinematics=per(kin), geometry=per(geo), assembly_batch=per(asm_t)), frames, asm


def single_frame_times(model, frames, repeats: int) -> dict:
    """One frame at a time (how a real-time caller would use it): assemble on 1 frame."""
    from musclefit import statics

    ts = []
    n = frames.n
    for r in range(repeats):
        i = (r * 37) % n
        one = statics.make_frames(model, frames.R[i:i + 1], frames.elbow[i:i + 1], frames.pronation[i:i + 1],
                                  frames.hand_load[i:i + 1], frames.gravity[i:i + 1])
        t0 = time.perf_counter()
        statics.assemble(model, one)
        ts.append(time.perf_counter() - t0)
    return stats_ms(ts)


def default_backends() -> dict:
    """The backend ``backend="auto"`` resolves to for a motion, per criterion (as the code says now)."""
    from musclefit import pipeline
    from musclefit.optim import criteria

    pick = getattr(pipeline, "auto_backend", None)
    out = {}
    for c in criteria:
        try:
            out[c] = pick(c) if pick is not None else None
        except Exception as exc:  # noqa: BLE001
            out[c] = f"error: {exc}"
    return out


def combos():
    """(backend, criterion) of every installed backend and criterion it takes."""
    from musclefit.optim import backends, criteria

    order = list(criteria)
    out = []
    for b in backends():
        if b["installed"]:
            out += [(b["name"], c) for c in order if c in b["criteria"]]
    return out


def timing_summary(run: dict) -> dict:
    return dict(solve=stats_ms(run["solve_s"]), backend_own=stats_ms(run["backend_s"]),
                problem_of=stats_ms(run["problem_s"]), build_s=run["build_s"],
                frames=len(run["solve_s"]), backends_used=run["backends_used"],
                fallback_frames=run["fallback_frames"], fallback_notes=run["notes"],
                status={s: sum(1 for r in run["records"].values() if r["status"] == s)
                        for s in {r["status"] for r in run["records"].values()}})


def bench_per_frame(cfg: Config, model) -> tuple[dict, dict]:
    """Every backend x criterion on both trials; reference; accuracy. Returns (json, kept)."""
    import musclefit
    from _bench_solvers import REFERENCE_OPTIONS, run_frames

    pcsa = model.pcsa * 1e-4
    out, kept = {}, {}
    for trial, (nseg, slen) in cfg.trials.items():
        motion = musclefit.read_motion(TRIALS[trial]["csv"])[0:cfg.trial_frames]
        bt, frames, asm = batch_times(model, motion, cfg.batch_repeats)
        if model.evaluator.compiled:
            # the same stages with the interpreted CasADi geometry, for comparison
            bt["interpreted"] = batch_times(musclefit.load_model(compiled=False), motion, cfg.batch_repeats)[0]
        n = frames.n
        runs = segments(n, nseg, slen)
        subset = flat(runs)
        arrays = [asm.A, asm.b, asm.lb, asm.ub, asm.scale, asm.passive, asm.cone, asm.glenoid_axes, asm.lengths,
                  asm.fibre_length] + [v for v in asm.geometry.values() if isinstance(v, np.ndarray)]
        entry = dict(frames=n, subset_frames=len(subset),
                     assembled_bytes_per_frame=sum(a.nbytes for a in arrays) / n, subset_runs=[[r[0], r[-1]] for r in runs], batch=bt,
                     single_frame_assemble=single_frame_times(model, frames, cfg.single_frame_repeats), combos={})
        log(f"{trial}: {n} frames; kinematics {bt['kinematics']['median_ms']:.3f} ms/frame, geometry "
            f"{bt['geometry']['median_ms']:.3f}, assembly {bt['assembly_batch']['median_ms']:.3f}")
        ref = {}
        for crit in ("activation2", "stress2", "force2", "activation3", "minmax"):
            opts = None if crit == "activation3" else REFERENCE_OPTIONS
            # a frame Clarabel cannot close at 1e-12 (measured: one min-max frame of ABD01 with the
            # das4_calibrated set) is taken from the fallback backend, which verifies its answer
            r = run_frames(asm, runs, pcsa, crit, "clarabel", options=opts, fallback="auto")
            ref[crit] = r["records"]
            entry.setdefault("reference", {})[crit] = dict(
                frames=len(subset), failed=sum(1 for v in r["records"].values() if v["x"] is None),
                options=opts or "clarabel backend defaults (cubic settings)", **violations(r["records"]))
        kept[trial] = dict(asm=asm, frames=frames, ref=ref, runs=runs, full={})
        for backend, crit in combos():
            t0 = time.perf_counter()
            try:
                e = _one_combo(cfg, asm, runs, pcsa, backend, crit, ref, n, model, kept[trial])
            except Exception as exc:  # noqa: BLE001 - one combination's failure is a result, not the end
                e = dict(error=f"{type(exc).__name__}: {exc}")
                log(f"{trial} {backend} {crit} FAILED: {e['error']}")
                entry["combos"][f"{backend}/{crit}"] = e
                continue
            entry["combos"][f"{backend}/{crit}"] = e
            log(f"{trial} {backend:11s} {crit:11s} solve median {e['solve']['median_ms']:.3f} ms p95 "
                f"{e['solve']['p95_ms']:.3f} on {e['frames']} frames ({e['measured_on']}); fallbacks "
                f"{e['fallback_frames']}; max dF {e['accuracy'].get('max_force_diff_N', float('nan')):.3g} N "
                f"[{time.perf_counter() - t0:.1f} s]")
        # the batched fast path solve_motion takes (daqp, quadratic criteria), on the whole trial
        from _bench_solvers import batch_fast_path

        for crit in ("activation2", "stress2", "force2", "activation3", "minmax"):
            try:
                r = batch_fast_path(asm, pcsa, crit)
            except Exception as exc:  # noqa: BLE001
                entry["combos"][f"daqp-batch/{crit}"] = dict(error=f"{type(exc).__name__}: {exc}")
                continue
            if r is None:
                continue
            e = timing_summary(r)
            e.update(measured_on="all", passes=1, accuracy=accuracy(r["records"], ref[crit], model.n_elements),
                     violations=violations(r["records"]), backend_resolved=r["backend_resolved"],
                     batch_wall_s=r["wall_s"])
            e["accuracy"]["note"] = "on the subset frames (where the reference is)"
            entry["combos"][f"daqp-batch/{crit}"] = e
            log(f"{trial} daqp batched {crit}: {e['solve']['median_ms']:.3f} ms/frame (set-up amortised), DAQP "
                f"{e['backend_own']['median_ms']:.3f} ms; handed back {e['fallback_frames']}")
        out[trial] = entry
    return out, kept


def _one_combo(cfg, asm, runs, pcsa, backend, crit, ref, n, model, keep) -> dict:
    """One backend and criterion on the subset, and on the whole trial if it fits the budget."""
    from _bench_solvers import run_frames

    sub = run_frames(asm, runs, pcsa, crit, backend)
    est = float(np.median(sub["solve_s"]) + np.median(sub["problem_s"])) * n
    use, where = sub, "subset"
    if cfg.budget_s > 0 and est <= cfg.budget_s:
        t0 = time.perf_counter()
        full = run_frames(asm, [list(range(n))], pcsa, crit, backend)
        took = time.perf_counter() - t0
        # fast enough: repeat the whole pass and take each frame's median over the passes
        passes = [full] + [run_frames(asm, [list(range(n))], pcsa, crit, backend, keep_x=False)
                           for _ in range(2 if 3 * took <= cfg.budget_s else 0)]
        if len(passes) > 1:
            for key in ("solve_s", "problem_s", "backend_s"):
                a = np.array([[np.nan if v is None else v for v in p[key]] for p in passes], float)
                full[key] = list(np.nanmedian(a, axis=0)) if np.isfinite(a).any() else full[key]
        full["passes"] = len(passes)
        use, where = full, "all"
        keep["full"][(backend, crit)] = full
    e = timing_summary(use)
    e.update(measured_on=where, passes=use.get("passes", 1), accuracy=accuracy(use["records"], ref[crit], model.n_elements),
             violations=violations(use["records"]), backend_resolved=use["backend_resolved"])
    if where == "all":
        # accuracy stays on the subset frames (where the reference is)
        e["accuracy"]["note"] = "on the subset frames (where the reference is)"
    return e


def bench_baselines(cfg: Config, model, kept: dict) -> dict:
    from _bench_solvers import cvxpy_rebuild, slsqp

    pcsa = model.pcsa * 1e-4
    out = {}
    for trial, k in kept.items():
        asm, ref = k["asm"], k["ref"]["activation2"]
        e = {}
        for name, fn, (nseg, slen) in (("cvxpy_rebuild", cvxpy_rebuild, cfg.cvxpy_frames),
                                       ("scipy_slsqp", slsqp, cfg.slsqp_frames)):
            # the baselines' runs are taken from the reference's runs so they share its frames
            runs = [r[:slen] for r in k["runs"][:: max(1, len(k["runs"]) // nseg)][:nseg]]
            r = fn(asm, runs, pcsa)
            e[name] = dict(criterion="activation2", frames=len(r["solve_s"]), solve=stats_ms(r["solve_s"]),
                           accuracy=accuracy(r["records"], ref, model.n_elements),
                           violations=violations(r["records"]))
            if "iterations" in r:
                e[name]["iterations_median"] = float(np.median(r["iterations"]))
            log(f"{trial} baseline {name}: {e[name]['solve']['median_ms']:.2f} ms/frame on {len(r['solve_s'])} "
                f"frames; failed {e[name]['accuracy']['failed_frames']}")
        out[trial] = e
    return out


# --------------------------------------------------------------------------- end to end
def bench_e2e(cfg: Config, per_frame: dict, tmp: Path) -> dict:
    """File to results file in fresh processes (one per backend; the default path per trial).

    A combination runs the whole trial when its per-frame estimate from the per-frame
    section says it fits ``cfg.e2e_budget_s``; otherwise the first frames of the trial, as
    many as fit the budget (at least ``cfg.e2e_min_frames``), written to a motion file.
    """
    import musclefit
    from musclefit.motion import write_motion_csv

    motions = {t: musclefit.read_motion(TRIALS[t]["csv"]) for t in cfg.trials}
    files: dict = {}

    def file_of(trial, n):
        m = motions[trial]
        if n >= m.n_frames:
            return str(TRIALS[trial]["csv"])
        if (trial, n) not in files:
            f = tmp / f"{trial}_first{n}.csv"
            write_motion_csv(m[0:n], f, comments=(f"the first {n} frames of {trial}",))
            files[(trial, n)] = str(f)
        return files[(trial, n)]

    plans = {}
    for trial, pf in per_frame.items():
        if trial not in cfg.e2e_trials:
            continue
        b = pf["batch"]
        fixed = b["kinematics"]["median_ms"] + b["geometry"]["median_ms"] + b["assembly_batch"]["median_ms"]
        n_all = motions[trial].n_frames
        for key, e in pf["combos"].items():
            backend, crit = key.split("/")
            if backend.endswith("-batch"):  # not a backend name: solve_motion takes that path itself
                continue
            if "error" in e:  # still try it end to end, on the fewest frames
                per = float("inf")
            else:
                per = (fixed + e["problem_of"]["median_ms"] + e["solve"]["median_ms"]) * 1e-3
            n = n_all if per * n_all <= cfg.e2e_budget_s else max(cfg.e2e_min_frames, int(cfg.e2e_budget_s / per) if per < float("inf") else 0)
            n = min(n, n_all)
            plans.setdefault(backend, []).append(dict(backend=backend, criterion=crit, trial=trial,
                                                      full_trial=n == n_all, file=file_of(trial, n)))
    out = dict(runs=[], processes=[])
    groups = [list(plans.values())] if cfg.quick else [[p] for p in plans.values()]
    # the default path (auto backend, activation2), one process per trial: its peak memory
    # is the memory of that trial
    nd = cfg.e2e_default_frames
    default = [[[dict(backend="auto", criterion="activation2", trial=t, full_trial=nd is None, repeats=cfg.e2e_repeats,
                      file=file_of(t, nd or motions[t].n_frames))]] for t in cfg.e2e_trials]
    for gi, g in enumerate(default + groups):
        plan = [item for p in g for item in p]
        pf = tmp / "plan.json"
        pf.write_text(json.dumps(plan))
        # the default path: cfg.e2e_processes processes, the median one reported (one process is
        # at the machine's mercy: the same computation ran at 1,850 and 3,130 frames/s in one run)
        tries = []
        for _ in range(cfg.e2e_processes if gi < len(default) else 1):
            r = run_child(["e2e", "--plan", pf, "--out", tmp] + (["--warmup"] if cfg.e2e_warmup else []))
            out["processes"].append(dict(backends=sorted({p["backend"] for p in plan}), maxrss_mb=r["maxrss_mb"],
                                         rss_after_load_mb=r["rss_after_load_mb"], load_model_s=r["load_model_s"],
                                         process_wall_s=r["process_wall_s"]))
            for run in r["runs"]:
                run["process_maxrss_mb"] = r["maxrss_mb"]
            tries.append(r["runs"])
        runs = tries[0]
        if len(tries) > 1:  # one item per plan: the median process by its rate
            fps = [t[0]["fps"] for t in tries]
            runs = [dict(sorted((t[0] for t in tries), key=lambda x: x["fps"])[len(tries) // 2], fps_processes=fps)]
        for run in runs:
            out["runs"].append(run)
            log(f"e2e {run['backend']:11s} {run['criterion']:11s} {run['trial']}: {run['fps']:.0f} frames/s on "
                f"{run['frames']} frames ({'whole trial' if run['full_trial'] else 'first frames'}); "
                f"used {run['backends_used']}" + (f"; processes {[round(x) for x in run['fps_processes']]}"
                                                   if "fps_processes" in run else ""))
    # the command line, as a user runs it: process start, imports, model load (cached), solve,
    # write; the wall time of the whole process
    import subprocess

    from _bench_common import single_thread_env

    out["cli"] = []
    # as after an install, Python's bytecode of musclefit's modules is cached (an editable
    # install writes it at the first import); a machine with PYTHONDONTWRITEBYTECODE set
    # would compile every module in every process (about 0.1-0.2 s here): the cache goes to
    # a folder of this run, and one untimed process writes it
    env = single_thread_env()
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(tmp / "pycache")
    out["cli_bytecode"] = "cached (PYTHONPYCACHEPREFIX, one untimed process first)"
    for t in cfg.e2e_trials:
        f = file_of(t, nd or motions[t].n_frames)
        res_file = tmp / f"cli_{t}.csv"
        cmd = [sys.executable, "-m", "musclefit.cli", "solve", f, "-o", str(res_file), "-q", "--accept-unsolved",
               "--force"]
        subprocess.run(cmd, capture_output=True, text=True, timeout=3600, env=env)
        walls = []
        for _ in range(cfg.e2e_repeats):  # fresh processes; the median is reported
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, env=env)
            walls.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                break
        wall = sorted(walls)[len(walls) // 2]
        n = nd or motions[t].n_frames
        out["cli"].append(dict(trial=t, frames=n, wall_s=wall, walls_s=walls, fps=n / wall, exit_status=proc.returncode,
                               command="musclefit solve " + Path(f).name + " -o results.csv -q --accept-unsolved"))
        log(f"CLI musclefit solve {t}: {wall:.2f} s for {n} frames ({n / wall:.0f} frames/s incl. start-up), "
            f"exit {proc.returncode}")
        if proc.returncode != 0:
            out["cli"][-1]["stderr"] = proc.stderr[-1000:]
    # a motion of which about half the frames the muscles cannot carry (issue 14): ABD01 with
    # seed 001's parameters and the passive model (benchmarks/results/feasibility.md: 100 of
    # 219 sampled frames solved), every unsolved frame diagnosed
    import re

    t = "ABD01" if "ABD01" in cfg.e2e_trials else cfg.e2e_trials[0]
    f = file_of(t, nd or motions[t].n_frames)
    res_file = tmp / "cli_infeasible.csv"
    compiled_weak = False
    if cfg.compile_geometry:
        # the weak set is its own model file, so its own compiled library: built first, as a
        # user's second run would find it (the default path's runs use the compiled geometry too)
        import musclefit

        t0 = time.perf_counter()
        compiled_weak = musclefit.load_model("das4_shoulder_barrientos2005", compiled=True).evaluator.compiled
        log(f"compiled the geometry of das4_shoulder_barrientos2005 in {time.perf_counter() - t0:.1f} s")
    cmd = [sys.executable, "-m", "musclefit.cli", "solve", f, "--model", "das4_shoulder_barrientos2005", "--passive",
           "-o", str(res_file), "-q", "--accept-unsolved"]
    # the median of three processes (one is at the machine's mercy: 440-820 frames/s for the
    # same code in one A/B session; one with --quick)
    runs = []
    for _ in range(1 if cfg.quick else 3):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, env=env)
        wall = time.perf_counter() - t0
        m = re.search(r"solve time: ([0-9.]+) s", proc.stdout)
        runs.append((float(m.group(1)) if m else math.inf, wall, proc))
        if proc.returncode != 0:
            break
    solve_s, wall, proc = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
    n = nd or motions[t].n_frames
    c = re.search(r"infeasible: (\d+)", proc.stdout)
    inf = dict(trial=t, frames=n, wall_s=wall, fps=n / wall, exit_status=proc.returncode, compiled_geometry=compiled_weak,
               solve_s=solve_s if math.isfinite(solve_s) else None, infeasible=int(c.group(1)) if c else None,
               solve_s_runs=[r[0] for r in runs], wall_s_runs=[r[1] for r in runs],
               diagnosis_lines=[ln for ln in proc.stdout.splitlines() if "could not carry" in ln or "infeasible"
                                in ln][:3],
               command=f"musclefit solve {Path(f).name} --model das4_shoulder_barrientos2005 --passive -q "
                       "--accept-unsolved")
    if inf["solve_s"]:
        inf["solve_fps"] = n / inf["solve_s"]
    if proc.returncode != 0:
        inf["stderr"] = proc.stderr[-1000:]
    out["cli_infeasible"] = inf
    log(f"CLI, half infeasible ({t}, barrientos2005 + passive): {wall:.2f} s for {n} frames, "
        f"{inf['infeasible']} infeasible; solve step {inf.get('solve_fps', float('nan')):.0f} frames/s")
    return out


# --------------------------------------------------------------------------- OpenSim
def bench_opensim(cfg: Config, model, kept: dict, tmp: Path) -> dict:
    from musclefit.crosscheck import opensim_available, opensim_static_optimization
    from _bench_solvers import run_frames

    if not opensim_available():
        return dict(available=False, note="opensim is not installed: OpenSim baseline not run")
    out = dict(available=True, trials={})
    pcsa = model.pcsa * 1e-4
    for trial, k in kept.items():
        if trial not in cfg.opensim_trials:
            continue
        t = TRIALS[trial]
        n = k["asm"].A.shape[0]
        nf = n if cfg.opensim_frames <= 0 else min(cfg.opensim_frames, n)
        first = 0 if nf == n else max(0, (n - nf) // 2)
        t0 = time.perf_counter()
        s = opensim_static_optimization(t["osim"], t["ik"], tmp / f"opensim_{trial}", frames=nf, first_frame=first,
                                        disable_constraints=["AC"])
        wall = time.perf_counter() - t0
        # ours on the same frames: the default path (the backend auto picks, activation2)
        frames = list(range(first, first + nf))
        db = default_backends().get("activation2") or "auto"
        ours = k["full"].get((db, "activation2"))
        if ours is None or not all(i in ours["records"] for i in frames):
            ours = run_frames(k["asm"], [frames], pcsa, "activation2", db)
        jr = s.get("joint_reaction") or {}
        os_gh = np.asarray(jr.get("force_magnitude_N", []), float)
        our_gh = np.array([ours["records"][i]["checks"]["gh_mag"] if ours["records"][i]["x"] is not None
                           else np.nan for i in frames])
        m = min(len(os_gh), len(our_gh))
        both = np.isfinite(os_gh[:m]) & np.isfinite(our_gh[:m])
        d = our_gh[:m][both] - os_gh[:m][both]
        # the frames line up: OpenSim's frame times against the motion file's times
        ot = np.asarray(s.get("frame_times") or [], float)
        mt = np.asarray(k["frames"].time, float)[first:first + len(ot)] if k["frames"].time is not None else ot
        align = float(np.max(np.abs(ot - mt))) if ot.size and ot.size == mt.size else None
        out["trials"][trial] = dict(
            model=Path(t["osim"]).name, ik=Path(t["ik"]).name, frames=int(s["n_frames"]), first_frame=first,
            disabled_constraints=s["disabled_constraints"], n_muscles=s["n_muscles"],
            failed_frames=s["n_failed_frames"], time_per_frame_s=s["time_per_frame_s"],
            time_per_frame_steady_s=s["time_per_frame_steady_s"], first_frame_s=s["first_frame_s"],
            setup_time_s=s["setup_time_s"], so_wall_s=s["wall_time_s"], call_wall_s=wall,
            jr_wall_s=jr.get("wall_time_s"), opensim_version=s["opensim_version"],
            gh=dict(opensim_mean_N=float(np.mean(os_gh[:m][both])), opensim_max_N=float(np.max(os_gh[:m][both])),
                    musclefit_mean_N=float(np.mean(our_gh[:m][both])),
                    musclefit_max_N=float(np.max(our_gh[:m][both])),
                    mean_diff_N=float(np.mean(d)), rms_diff_N=float(np.sqrt(np.mean(d ** 2))),
                    correlation=float(np.corrcoef(our_gh[:m][both], os_gh[:m][both])[0, 1]) if both.sum() > 2
                    else None, frames=int(both.sum())),
            musclefit_backend=db, musclefit_solve=stats_ms(ours["solve_s"]), max_time_misalignment_s=align)
        log(f"OpenSim SO {trial}: {s['time_per_frame_steady_s'] * 1e3:.1f} ms/frame steady, "
            f"{s['time_per_frame_s'] * 1e3:.1f} ms/frame with start-up, on {s['n_frames']} frames; GH mean "
            f"{out['trials'][trial]['gh']['opensim_mean_N']:.0f} N vs ours "
            f"{out['trials'][trial]['gh']['musclefit_mean_N']:.0f} N")
    return out


# --------------------------------------------------------------------------- scaling
def bench_scaling(cfg: Config, tmp: Path, backend: str) -> dict:
    out = []
    for n in cfg.scaling_lengths:
        r = run_child(["scaling", "--length", n, "--chunk", cfg.scaling_chunk, "--backend", backend,
                       "--criterion", "activation2", "--out", tmp / f"scaling_{n}.csv"])
        out.append(r)
        log(f"scaling {n} frames ({backend}): {r['fps']:.0f} frames/s, peak RSS {r['maxrss_mb']:.0f} MB")
    api = []
    for n in cfg.scaling_api_lengths:
        r = run_child(["scaling-api", "--length", n, "--backend", "auto", "--criterion", "activation2",
                       "--out", tmp / f"scaling_api_{n}.csv"])
        api.append(r)
        log(f"solve_motion on {n} frames in memory: {r['fps']:.0f} frames/s, peak RSS {r['maxrss_mb']:.0f} MB")
    return dict(backend=backend, criterion="activation2", chunk=cfg.scaling_chunk, runs=out, api=api)


def bench_elements(cfg: Config, per_frame_all: dict) -> dict:
    """The 96-element set against the 103-element set: batch costs and solves on ABD01."""
    import musclefit
    from _bench_solvers import run_frames

    out = {}
    motion = musclefit.read_motion(TRIALS["ABD01"]["csv"])[0:cfg.trial_frames]
    for elements in ("shoulder", "all"):
        # interpreted geometry for both sets (compiling the 96-element set would cost another
        # minute of C compiling): the comparison is of the element count, not of the compiler
        model = musclefit.load_model(elements=elements, compiled=False)
        bt, frames, asm = batch_times(model, motion, cfg.batch_repeats)
        runs = segments(frames.n, *cfg.elements_frames)
        e = dict(n_elements=model.n_elements, batch=bt, solves={})
        for backend in ("clarabel", "daqp"):
            r = run_frames(asm, runs, model.pcsa * 1e-4, "activation2", backend, keep_x=False)
            e["solves"][backend] = dict(solve=stats_ms(r["solve_s"]), problem_of=stats_ms(r["problem_s"]),
                                        frames=len(r["solve_s"]), fallback_frames=r["fallback_frames"])
        out[elements] = e
        log(f"elements {elements} ({model.n_elements}): geometry {bt['geometry']['median_ms']:.3f} ms/frame, "
            f"daqp solve {e['solves']['daqp']['solve']['median_ms']:.3f} ms")
    return out


def bench_profile(cfg: Config, model) -> dict:
    """cProfile of ``solve_motion`` with the defaults on the first frames of ABD01."""
    import musclefit

    motion = musclefit.read_motion(TRIALS["ABD01"]["csv"])[0:cfg.profile_frames]
    musclefit.solve_motion(model, motion[0:2])  # imports and compilation out of the profile
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    res = musclefit.solve_motion(model, motion)
    pr.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(pr, stream=io.StringIO())
    total = st.total_tt
    rows = []
    for (fn, line, name), (cc, nc, tt, ct, _) in st.stats.items():
        rows.append(dict(function=name, file=_short(fn), line=line, ncalls=nc, tottime_s=tt, cumtime_s=ct))
    top_tot = sorted(rows, key=lambda r: -r["tottime_s"])[:15]
    top_cum = sorted([r for r in rows if "musclefit" in r["file"]], key=lambda r: -r["cumtime_s"])[:15]
    for r in top_tot + top_cum:
        r["tottime_frac"] = r["tottime_s"] / total
        r["ms_per_frame_tot"] = r["tottime_s"] / motion.n_frames * 1e3
        r["ms_per_frame_cum"] = r["cumtime_s"] / motion.n_frames * 1e3
    return dict(frames=motion.n_frames, backend_used=res.metadata.get("backends_used"), wall_s=wall,
                profiled_total_s=total, top_tottime=top_tot, top_cumtime_musclefit=top_cum)


def _short(fn: str) -> str:
    p = fn.replace("\\", "/")
    for key in ("site-packages/", "musclefit/", "lib/python3"):
        if key in p:
            return p[p.index(key):]
    return p


# --------------------------------------------------------------------------- main
def _lengths(text: str) -> tuple[int, ...]:
    try:
        v = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give whole numbers of frames separated by commas, "
                                         "e.g. 1000,10000") from None
    if not v or min(v) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: every length must be at least 1 frame")
    return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few frames per backend and criterion (smoke run)")
    ap.add_argument("--out", default=None, help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--name", default=None, help="file stem (default latest, quick with --quick)")
    ap.add_argument("--no-opensim", action="store_true", help="skip the OpenSim baseline")
    ap.add_argument("--render", default=None, metavar="JSON",
                    help="only re-write the Markdown (and targets) of an existing result JSON")
    ap.add_argument("--scaling-lengths", type=_lengths, default=None,
                    help="comma-separated motion lengths in frames (default 1000,10000,100000; quick 100)")
    a = ap.parse_args(argv)
    if a.render:
        from _bench_report import render, targets

        jpath = Path(a.render)
        try:
            result = json.loads(jpath.read_text())
        except (OSError, ValueError) as exc:
            ap.error(f"--render {jpath}: cannot read a result JSON ({exc})")
        result["targets"] = round_floats(targets(result))
        jpath.write_text(json.dumps(result, indent=1) + "\n")
        jpath.with_suffix(".md").write_text(render(result))
        log(f"re-rendered {jpath.with_suffix('.md')}")
        return 0
    cfg = Config(a.quick)
    if a.scaling_lengths:
        cfg.scaling_lengths = a.scaling_lengths
    out_dir = Path(a.out) if a.out else DEFAULT_OUT
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".write_test_{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        ap.error(f"--out {out_dir}: cannot write there ({exc.strerror}); choose a writable folder")
    name = a.name or ("quick" if a.quick else "latest")
    warnings.simplefilter("ignore")
    t_start = time.perf_counter()
    result = dict(machine=machine_info(), config=cfg.as_dict(), mode="quick" if a.quick else "full")
    log(f"machine: {result['machine']['cpu']}, {result['machine']['cpus_available']} cpus; "
        f"load {result['machine']['load_average_at_start']}")
    tmp = Path(tempfile.mkdtemp(prefix="musclefit_bench_"))
    errors = {}

    def section(key, fn, *args):
        # a failing section is recorded (and makes the exit status 1), the others still run
        t0 = time.perf_counter()
        try:
            result[key] = fn(*args)
        except Exception as exc:  # noqa: BLE001 - reported in the JSON, the Markdown and stderr
            import traceback

            errors[key] = f"{type(exc).__name__}: {exc}"
            result[key] = dict(error=errors[key], traceback=traceback.format_exc()[-4000:])
            log(f"section {key} FAILED: {errors[key]}")
        result.setdefault("section_wall_s", {})[key] = time.perf_counter() - t0

    try:
        import musclefit

        user_cache = os.environ.get("MUSCLEFIT_CACHE")
        bench_cache = tmp / "cache"
        section("build", bench_build, cfg, bench_cache if cfg.compile_geometry else None)
        if cfg.compile_geometry and bench_cache.is_dir():
            # the rest of the run (this process and every child) loads the model with the
            # compiled geometry from the benchmark's own cache: the fastest the code offers
            os.environ["MUSCLEFIT_CACHE"] = str(bench_cache)
        model = musclefit.load_model()
        if cfg.compile_geometry and not model.evaluator.compiled:
            # the model's cache key changed after the build section compiled (someone changed the
            # model file or the geometry code meanwhile): compile again for this key
            log("compiled geometry not found for the current cache key: compiling again")
            t0 = time.perf_counter()
            model = musclefit.load_model(compiled=True)
            result["recompiled_geometry_s"] = time.perf_counter() - t0
        result["default_backend"] = default_backends()
        result["model"] = dict(name=model.name, n_elements=model.n_elements, file=str(Path(model.spec.path).name),
                               compiled_geometry=model.evaluator.compiled,
                               cache=os.environ.get("MUSCLEFIT_CACHE", "the user's default cache"))
        t0 = time.perf_counter()
        result["per_frame"], kept = bench_per_frame(cfg, model)
        result.setdefault("section_wall_s", {})["per_frame"] = time.perf_counter() - t0
        section("baselines", bench_baselines, cfg, model, kept)
        section("e2e", bench_e2e, cfg, result["per_frame"], tmp)
        if a.no_opensim:
            result["opensim"] = dict(available=False, note="skipped (--no-opensim)")
        else:
            section("opensim", bench_opensim, cfg, model, kept, tmp)
        section("scaling", bench_scaling, cfg, tmp, (result.get("default_backend") or {}).get("activation2") or "daqp")
        section("elements", bench_elements, cfg, result["per_frame"])
        section("profile", bench_profile, cfg, model)
    finally:
        if cfg.compile_geometry:
            os.environ.pop("MUSCLEFIT_CACHE", None)
            if user_cache is not None:
                os.environ["MUSCLEFIT_CACHE"] = user_cache
        shutil.rmtree(tmp, ignore_errors=True)
    result["errors"] = errors
    result["total_wall_s"] = time.perf_counter() - t_start
    from _bench_report import render, targets

    result["targets"] = targets(result)
    result = round_floats(result, 4)
    jpath = out_dir / f"{name}.json"
    jpath.write_text(json.dumps(result, indent=1) + "\n")
    mpath = out_dir / f"{name}.md"
    mpath.write_text(render(result))
    log(f"wrote {jpath} and {mpath} in {result['total_wall_s']:.0f} s")
    if errors:
        log(f"{len(errors)} section(s) failed: {', '.join(errors)} (see 'errors' in {jpath})")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
