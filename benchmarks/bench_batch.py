"""musclefit batch: frames/s of the 14 shipped trials on 1 and 2 Dask workers, speed-up, overhead.

Usage::

    python benchmarks/bench_batch.py                 # interpreted and compiled geometry (compiles once, ~1 min)
    python benchmarks/bench_batch.py --no-compile    # the model cache as it is only
    python benchmarks/bench_batch.py --workers 1,2,4 --out DIR --name NAME

Writes ``<out>/<name>.json`` (every number) and ``<out>/<name>.md`` (the table), by default
``benchmarks/results/batch_latest.{json,md}``.

What is measured, for each geometry (the interpreted CasADi geometry; with ``--compile``, the
default, also the compiled one, built once into the benchmark's own cache folder, which the
workers then load) on the 14 trials of ``datasets/motion/seth2019/*.csv`` with the default
options:

- ``serial``: a plain loop in this process, no Dask: ``read_motion`` -> ``solve_motion`` ->
  the Parquet partition, trial after trial (the model loaded once, before the clock);
- ``batch, N workers``: :func:`musclefit.batch.solve_batch` into an empty folder with a new
  LocalCluster of N single-threaded worker processes, everything inside the call timed:
  the cluster's start-up, the workers' imports and model loading, reading, solving,
  writing, the summary.

Frames/s is the trials' frames over the wall time. The solve time of a trial is
``solve_motion``'s own (``metadata["wall_time_s"]``: building the frames and solving them).
Overhead per trial, as asked in issue 16, is the batch's wall time minus the sum of the
trials' solve times, divided by the trials; with N workers the comparable figure is in
core-seconds, ``(N x wall - sum of solve times) / trials``: what each trial costs beyond its
solve (start-up, imports, model loading, reading, writing, scheduling, the idle tail).
"""
from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")  # one BLAS thread a process, as the workers have; must precede numpy

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _bench_common import MOTIONS, machine_info, round_floats  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "results"


def log(msg: str) -> None:
    print(f"[bench_batch {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def compiled_in_fresh_process() -> bool:
    """Whether a fresh process (as a worker is) loads the default model with the compiled geometry."""
    code = "import musclefit; m = musclefit.load_model(); print(m.evaluator.compiled)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ), timeout=300)
    return r.stdout.strip().endswith("True")


def serial(files: list[Path], out: Path, compiled: bool) -> dict:
    """The trials one after the other in this process, written as the batch writes them."""
    import pyarrow as pa

    import musclefit
    from musclefit import batch as mb

    model = musclefit.load_model(compiled=True if compiled else None)
    solve, cpu = [], []
    t0 = time.perf_counter()
    frames = 0
    for f in files:
        motion = musclefit.read_motion(f)
        tc = time.thread_time()
        res = musclefit.solve_motion(model, motion)
        cpu.append(time.thread_time() - tc)
        solve.append(res.metadata["wall_time_s"])
        frames += len(res.table)
        mb._write_table(mb.partition_path(out, "seth2019", f.stem), pa.Table.from_pandas(res.table,
                                                                                          preserve_index=False), {})
    wall = time.perf_counter() - t0
    return dict(kind="serial", workers=1, trials=len(files), frames=frames, wall_s=wall, sum_solve_s=sum(solve),
                sum_solve_cpu_s=sum(cpu), frames_per_s=frames / wall, load_average=os.getloadavg()[0],
                compiled_geometry=model.evaluator.compiled)


def batch(folder: Path, out: Path, workers: int) -> dict:
    from musclefit import batch as mb

    t0 = time.perf_counter()
    s = mb.solve_batch(folder, out, workers=workers)
    wall = time.perf_counter() - t0
    if not (s["outcome"] == "done").all():
        raise RuntimeError(f"trials not solved: {s.loc[s['outcome'] != 'done', ['trial', 'error']].to_dict('records')}")
    frames = int(s["frames"].sum())
    solve = float(s["solve_s"].sum())
    task = float(s["wall_s"].sum())
    n = len(s)
    return dict(kind="batch", workers=workers, trials=n, frames=frames, solved_frames=int(s["solved"].sum()),
                wall_s=wall, cluster_start_s=s.attrs["cluster_start_s"], solving_wall_s=s.attrs["solving_wall_s"],
                sum_solve_s=solve, sum_solve_cpu_s=float(s["solve_cpu_s"].sum()), sum_task_s=task,
                frames_per_s=frames / wall, frames_per_s_after_start=frames / s.attrs["solving_wall_s"],
                overhead_per_trial_s=(wall - solve) / n,
                core_overhead_per_trial_s=(workers * wall - solve) / n,
                in_task_overhead_per_trial_s=(task - solve) / n,
                solve_s_per_frame_ms=1e3 * solve / frames, load_average=os.getloadavg()[0])


def fastest(runs: list[dict]) -> dict:
    """The repeat with the least wall time (the machine is shared: the least disturbed one),
    with every repeat's wall time and load average beside it."""
    best = dict(min(runs, key=lambda r: r["wall_s"]))
    best["repeats_wall_s"] = [r["wall_s"] for r in runs]
    best["repeats_load_average"] = [r["load_average"] for r in runs]
    return best


def run_geometry(label: str, files, folder: Path, tmp: Path, worker_counts, compiled: bool, repeats: int) -> dict:
    """Serial loop and batches, the repeats interleaved (serial, 1, 2, serial, 1, 2, ...) so
    that every configuration meets the same share of the machine's other work."""
    out = dict(geometry=label, compiled_in_workers=compiled_in_fresh_process())
    log(f"{label}: fresh processes load the compiled geometry: {out['compiled_in_workers']}")
    runs: dict = {"serial": []}
    for i in range(repeats):
        r = serial(files, tmp / f"serial-{label}-{i}", compiled)
        runs["serial"].append(r)
        log(f"{label} serial: {r['frames_per_s']:.0f} frames/s ({r['wall_s']:.1f} s; load {r['load_average']:.1f})")
        for w in worker_counts:
            r = batch(folder, tmp / f"batch-{label}-{w}-{i}", w)
            runs.setdefault(str(w), []).append(r)
            log(f"{label} batch {w} workers: {r['frames_per_s']:.0f} frames/s ({r['wall_s']:.1f} s, start-up "
                f"{r['cluster_start_s']:.1f} s; load {r['load_average']:.1f})")
    out["serial"] = fastest(runs.pop("serial"))
    out["batch"] = {w: fastest(rs) for w, rs in runs.items()}
    base = out["batch"][str(worker_counts[0])]
    for w in worker_counts[1:]:
        r = out["batch"][str(w)]
        r["speedup_vs_%d_workers" % worker_counts[0]] = base["wall_s"] / r["wall_s"]
        r["speedup_after_start_vs_%d_workers" % worker_counts[0]] = base["solving_wall_s"] / r["solving_wall_s"]
    return out


def table(result: dict) -> list[list[str]]:
    rows = []
    for g in result["geometries"]:
        s = g["serial"]
        rows.append([g["geometry"], "serial loop (no Dask)", f"{s['frames']}", f"{s['wall_s']:.1f}", "-",
                     f"{s['frames_per_s']:.0f}", "-", "-", f"{(s['wall_s'] - s['sum_solve_s']) / s['trials']:.3f}",
                     "-"])
        for w, r in g["batch"].items():
            sp = next((v for k, v in r.items() if k.startswith("speedup_vs_")), None)
            rows.append([g["geometry"], f"batch, {w} worker{'s' if w != '1' else ''}", f"{r['frames']}",
                         f"{r['wall_s']:.1f}", f"{r['cluster_start_s']:.1f}", f"{r['frames_per_s']:.0f}",
                         f"{r['frames_per_s_after_start']:.0f}", "-" if sp is None else f"{sp:.2f}x",
                         f"{r['overhead_per_trial_s']:.3f}", f"{r['core_overhead_per_trial_s']:.3f}"])
    return rows


HEAD = ["geometry", "run", "frames", "wall [s]", "cluster start [s]", "frames/s", "frames/s after start",
        "speed-up", "wall - sum(solve), per trial [s]", "core-s beyond solve, per trial"]


def markdown(result: dict) -> str:
    m = result["machine"]
    lines = ["# musclefit batch benchmark", "",
             f"Run {m['date']} on {m['cpu']} ({m['cpus_available']} CPUs available, shared with other work; load "
             f"average at start {m['load_average_at_start']}, at the end {result.get('load_average_at_end')}), "
             f"{m['os']}, Python {m['python']}, musclefit commit {m['git_commit']}"
             f"{' (tree modified)' if m['musclefit_tree_modified'] else ''}; BLAS/OpenMP threads {m['threads']}; "
             f"dask {result['dask']}, distributed {result['distributed']}. Total wall time "
             f"{result['total_wall_s']:.0f} s.", "",
             "Packages: " + ", ".join(f"{k} {v}" for k, v in m["packages"].items() if v) + ".", "",
             f"{result['trials']} trials of `datasets/motion/seth2019/*.csv` ({result['frames']} frames), default "
             f"options (activation2, backend auto, static). Side by side in one run; each row the fastest of "
             f"{result['repeats']} repeat(s). Generated by `python benchmarks/bench_batch.py`; numbers are measured, "
             "never typed in.", "",
             "| " + " | ".join(HEAD) + " |", "| " + " | ".join("---" for _ in HEAD) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in table(result)]
    lines += ["", "- frames/s: the trials' frames over the wall time of the whole call (cluster start-up, worker "
              "imports and model loading, reading, solving, writing the partitions and the summary); "
              "\"after start\": from the first submission to the last result.",
              "- speed-up: wall time on the first worker count over this one's.",
              "- wall - sum(solve), per trial: the batch's wall time minus the sum of the trials' `solve_motion` "
              "times, over the trials (issue 16's definition; with N workers it goes negative as the solves "
              "overlap); core-s beyond solve: (N x wall - sum of solve times) / trials, what a trial costs on "
              "top of its solve in core-seconds."]
    for g in result["geometries"]:
        lines.append(f"- {g['geometry']}: fresh worker processes load the compiled geometry: "
                     f"{g['compiled_in_workers']}; sum of the trials' solve times (wall / CPU of the solving thread) "
                     + ", ".join(f"{w} worker{'s' if w != '1' else ''} {r['sum_solve_s']:.1f} / "
                                 f"{r['sum_solve_cpu_s']:.1f} s ({r['solve_s_per_frame_ms']:.2f} ms a frame)"
                                 for w, r in g["batch"].items())
                     + f"; serial {g['serial']['sum_solve_s']:.1f} / {g['serial']['sum_solve_cpu_s']:.1f} s. "
                     "Wall time of each repeat: " + "; ".join(
                         f"{k} {', '.join(f'{x:.1f}' for x in r['repeats_wall_s'])} s (load "
                         f"{', '.join(f'{x:.1f}' for x in r['repeats_load_average'])})"
                         for k, r in [("serial", g["serial"])] + [(f"{w} w", r) for w, r in g["batch"].items()]) + ".")
    lines.append("- The machine is shared with other work: a solve whose wall time exceeds its CPU time waited for a "
                 "core; speed-ups measured while the load average exceeds the cores are the machine's, not the "
                 "batch's.")
    if result.get("errors"):
        lines += ["", "Errors: " + "; ".join(f"{k}: {v}" for k, v in result["errors"].items())]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2", help="worker counts, comma separated (default 1,2)")
    ap.add_argument("--no-compile", action="store_true",
                    help="only the model cache as it is (default: also the compiled geometry, compiled once into the "
                         "benchmark's own cache folder, about a minute and 1.2 GB)")
    ap.add_argument("--out", default=None, help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--name", default="batch_latest", help="file stem (default batch_latest)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="runs of each configuration; the fastest is reported, every wall time recorded (default 1)")
    a = ap.parse_args(argv)
    try:
        counts = [int(x) for x in a.workers.split(",") if x.strip()]
        assert counts and all(c >= 1 for c in counts)
    except (ValueError, AssertionError):
        ap.error(f"--workers {a.workers!r}: give worker counts >= 1, comma separated, e.g. 1,2")
    out_dir = Path(a.out) if a.out else DEFAULT_OUT
    out_dir.mkdir(parents=True, exist_ok=True)
    warnings.simplefilter("ignore")

    import dask
    import distributed

    import musclefit

    t_start = time.perf_counter()
    files = sorted(MOTIONS.glob("*.csv"))
    result = dict(machine=machine_info(), dask=dask.__version__, distributed=distributed.__version__,
                  trials=len(files), worker_counts=counts, repeats=a.repeats, geometries=[], errors={})
    tmp = Path(tempfile.mkdtemp(prefix="musclefit_bench_batch_"))
    try:
        model = musclefit.load_model()  # the cache the workers load from
        result["model"] = dict(name=model.name, n_elements=model.n_elements)
        g = run_geometry("as cached" if model.evaluator.compiled else "interpreted",
                         files, MOTIONS, tmp, counts, compiled=False,
                         repeats=a.repeats)
        result["geometries"].append(g)
        result["frames"] = g["serial"]["frames"]
        if not a.no_compile and not model.evaluator.compiled:
            cache = tmp / "cache"
            old = os.environ.get("MUSCLEFIT_CACHE")
            os.environ["MUSCLEFIT_CACHE"] = str(cache)  # the workers inherit it
            try:
                t0 = time.perf_counter()
                log("compiling the geometry into the benchmark's cache (about a minute)")
                musclefit.load_model(compiled=True)
                result["compile_s"] = time.perf_counter() - t0
                result["geometries"].append(run_geometry("compiled", files, MOTIONS, tmp, counts, compiled=True,
                                                         repeats=a.repeats))
            except Exception as exc:  # noqa: BLE001  recorded; the interpreted figures stand
                result["errors"]["compiled"] = f"{type(exc).__name__}: {exc}"
                log(f"compiled geometry FAILED: {result['errors']['compiled']}")
            finally:
                if old is None:
                    os.environ.pop("MUSCLEFIT_CACHE", None)
                else:
                    os.environ["MUSCLEFIT_CACHE"] = old
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result["total_wall_s"] = time.perf_counter() - t_start
    result["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    result = round_floats(result)
    (out_dir / f"{a.name}.json").write_text(json.dumps(result, indent=1) + "\n")
    md = markdown(result)
    (out_dir / f"{a.name}.md").write_text(md)
    widths = [max(len(h), *(len(r[i]) for r in table(result))) for i, h in enumerate(HEAD)]
    print("  ".join(h.ljust(w) for h, w in zip(HEAD, widths)))
    for r in table(result):
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    print(f"wrote {out_dir / (a.name + '.json')} and {out_dir / (a.name + '.md')}")
    return 1 if result["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
