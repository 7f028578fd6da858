"""Benchmark work that needs a fresh process: model build, end to end, memory, scaling.

Run by ``benchmarks/run.py`` as ``python benchmarks/_bench_child.py COMMAND ...``; prints
one JSON line. A fresh process is needed because ``load_model`` memoises built models in
the process, and because the peak memory (``getrusage`` max RSS) is per process.

Commands
--------
``build --elements all|shoulder --compiled none|true|false``
    Import musclefit and ``load_model(elements, compiled)`` with ``MUSCLEFIT_CACHE`` as the
    caller set it (empty folder: cold build; filled: cached; ``compiled true`` also compiles
    the geometry to machine code when the cache has no library yet).
``e2e --plan PLAN.json --out DIR [--warmup]``
    For each (backend, criterion, motion file) of the plan: ``read_motion`` -> ``solve_motion`` ->
    ``Results.to_csv``, timed from before the read to after the write (the model is
    loaded from the cache first and timed apart); an item's ``repeats`` passes (default 1),
    the median one reported.
``scaling --length N --chunk C --backend B --criterion C --elements E --out FILE``
    A motion of N frames made by repeating the recorded ABD01 trial (time continued),
    processed chunk by chunk: Motion chunk -> ``frames_from_motion`` -> ``assemble`` ->
    ``problem_of`` / ``Solver.solve`` per frame (warm start across chunks) -> rows
    appended to a CSV file. Only one chunk is held in memory at a time.
``scaling-api --length N --backend B --criterion C --out FILE``
    The same long motion built in memory and given to ``solve_motion`` (then
    ``Results.to_csv``): what the public API costs in time and peak memory.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _bench_common import TRIALS, maxrss_mb, rss_mb  # noqa: E402


def cmd_build(a) -> dict:
    t0 = time.perf_counter()
    import musclefit  # noqa: F401
    import casadi  # noqa: F401
    t1 = time.perf_counter()
    compiled = {"none": None, "true": True, "false": False}[a.compiled]
    model = musclefit.load_model(elements=a.elements, compiled=compiled)
    t2 = time.perf_counter()
    return dict(import_s=t1 - t0, load_model_s=t2 - t1, build_time_s=model.build_time,
                n_elements=model.n_elements, compiled_geometry=model.evaluator.compiled,
                cache_key=getattr(model, "cache_key", None), maxrss_mb=maxrss_mb())


def cmd_e2e(a) -> dict:
    import musclefit

    plan = json.loads(Path(a.plan).read_text())
    t0 = time.perf_counter()
    model = musclefit.load_model(elements=a.elements)
    load_s = time.perf_counter() - t0
    rss_loaded = rss_mb()
    out_dir = Path(a.out)
    runs = []
    for item in plan:
        backend, crit, f = item["backend"], item["criterion"], item["file"]
        warm = None
        if a.warmup:
            # compile and first-import costs are not per-frame costs: a 2-frame solve first,
            # timed apart ('warmup_s')
            tw = time.perf_counter()
            musclefit.solve_motion(model, musclefit.read_motion(f)[0:2], criterion=crit, backend=backend)
            warm = time.perf_counter() - tw
        out = out_dir / f"{Path(f).stem}_{backend}_{crit}.csv"
        passes = []
        for _ in range(int(item.get("repeats", 1))):  # the median pass is reported
            t = time.perf_counter()
            motion = musclefit.read_motion(f)
            t_read = time.perf_counter()
            res = musclefit.solve_motion(model, motion, criterion=crit, backend=backend)
            t_solve = time.perf_counter()
            res.to_csv(out)
            t_end = time.perf_counter()
            passes.append((t_end - t, t_read - t, t_solve - t_read, t_end - t_solve))
        total, read_s, solve_s, write_s = sorted(passes)[len(passes) // 2]
        n = motion.n_frames
        runs.append(dict(backend=backend, criterion=crit, file=Path(f).name, trial=item.get("trial"),
                         full_trial=item.get("full_trial"), frames=n, seconds=total,
                         read_s=read_s, solve_s=solve_s, write_s=write_s, passes_s=[p[0] for p in passes],
                         fps=n / total, warmup_s=warm, status=dict(Counter(res.table["status"])),
                         backends_used=res.metadata.get("backends_used"),
                         results_bytes=out.stat().st_size))
        out.unlink()
    return dict(elements=a.elements, load_model_s=load_s, rss_after_load_mb=rss_loaded,
                maxrss_mb=maxrss_mb(), runs=runs)


def _chunk_motion(motion, start: int, count: int):
    """Frames ``start .. start+count-1`` of the recorded motion repeated end to end."""
    import numpy as np

    n = motion.n_frames
    idx = (start + np.arange(count)) % n
    dt = float(np.median(np.diff(motion.time)))
    fields = {}
    for name in ("clavicle", "scapula", "humerus", "thorax", "elbow_flexion", "forearm_pronation", "hand_load_kg"):
        v = getattr(motion, name)
        fields[name] = None if v is None else v[idx]
    rows = None if motion.rows is None else motion.rows[idx]
    return replace(motion, time=(start + np.arange(count)) * dt, rows=rows, **fields)


def cmd_scaling(a) -> dict:
    import numpy as np

    import musclefit
    from musclefit import kinematics, statics
    from musclefit.optim import make_solver

    model = musclefit.load_model(elements=a.elements)
    motion = musclefit.read_motion(TRIALS["ABD01"]["csv"])
    pcsa = model.pcsa * 1e-4
    names = list(model.element_names)
    header = ["time", "status", "objective"] + [f"force.{e}" for e in names] + \
        ["gh.x", "gh.y", "gh.z", "gh.magnitude", "residual.force", "residual.moment"]
    rss0 = rss_mb()
    t_kin = t_geo = t_asm = t_solve = t_write = 0.0
    solver = None
    prev = None
    status = Counter()
    used = Counter()
    out = Path(a.out)
    t_start = time.perf_counter()
    with open(out, "w") as fh:
        fh.write(",".join(header) + "\n")
        for start in range(0, a.length, a.chunk):
            count = min(a.chunk, a.length - start)
            t0 = time.perf_counter()
            mchunk = _chunk_motion(motion, start, count)
            frames, _ = kinematics.frames_from_motion(model, mchunk)
            t1 = time.perf_counter()
            asm = statics.assemble(model, frames)
            t_kin += t1 - t0
            t_geo += asm.timings["geometry"]
            t_asm += asm.timings["assembly"]
            block = np.full((count, len(header) - 2), np.nan)
            st = []
            lay = asm.layout
            for i in range(count):
                ta = time.perf_counter()
                p = statics.problem_of(asm, i, pcsa)
                tb = time.perf_counter()
                if solver is None:
                    solver = make_solver(p, a.criterion, a.backend)
                s = solver.solve(p, warm=prev)
                tc = time.perf_counter()
                t_asm += tb - ta
                t_solve += tc - tb
                st.append(s.status)
                status[s.status] += 1
                used[s.backend] += 1
                block[i, 0] = s.objective
                if s.x is not None:
                    prev = s
                    k = lay.n_muscles
                    block[i, 1:1 + k] = s.x[:k]
                    g = s.x[lay.gh]
                    block[i, 1 + k:4 + k] = g
                    block[i, 4 + k] = float(np.linalg.norm(g))
                    r = asm.A[i] @ s.x - asm.b[i]
                    block[i, 5 + k] = float(np.max(np.abs(np.r_[r[0:3], r[6:9], r[12:15]])))
                    block[i, 6 + k] = float(np.max(np.abs(np.r_[r[3:6], r[9:12], r[15:18]])))
                else:
                    prev = None
            td = time.perf_counter()
            lines = []
            for i in range(count):
                vals = ",".join("" if not np.isfinite(v) else f"{v:.6g}" for v in block[i])
                lines.append(f"{frames.time[i]:.6f},{st[i]},{vals}")
            fh.write("\n".join(lines) + "\n")
            t_write += time.perf_counter() - td
            del asm, frames, mchunk, block
    wall = time.perf_counter() - t_start
    size = out.stat().st_size
    out.unlink()
    return dict(length=a.length, chunk=a.chunk, backend=a.backend, criterion=a.criterion, elements=a.elements,
                n_elements=model.n_elements, wall_s=wall, fps=a.length / wall,
                split_s=dict(kinematics=t_kin, geometry=t_geo, assembly=t_asm, solve=t_solve, write=t_write),
                status=dict(status), backends_used=dict(used), rss_after_load_mb=rss0, maxrss_mb=maxrss_mb(),
                results_bytes=size)


def cmd_scaling_api(a) -> dict:
    """``solve_motion`` + ``Results.to_csv`` on a long motion held in memory (the public API)."""
    import musclefit

    model = musclefit.load_model(elements=a.elements)
    motion = _chunk_motion(musclefit.read_motion(TRIALS["ABD01"]["csv"]), 0, a.length)
    rss0 = rss_mb()
    out = Path(a.out)
    t0 = time.perf_counter()
    res = musclefit.solve_motion(model, motion, criterion=a.criterion, backend=a.backend)
    t1 = time.perf_counter()
    res.to_csv(out)
    t2 = time.perf_counter()
    size = out.stat().st_size
    out.unlink()
    return dict(length=a.length, backend=a.backend, criterion=a.criterion, elements=a.elements, wall_s=t2 - t0,
                solve_s=t1 - t0, write_s=t2 - t1, fps=a.length / (t2 - t0),
                status=dict(Counter(res.table["status"])), backends_used=res.metadata.get("backends_used"),
                rss_with_motion_mb=rss0, maxrss_mb=maxrss_mb(), results_bytes=size)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build")
    b.add_argument("--elements", default="all")
    b.add_argument("--compiled", default="none", choices=["none", "true", "false"],
                   help="load_model(compiled=None|True|False)")
    e = sub.add_parser("e2e")
    e.add_argument("--plan", required=True, help="JSON file: list of {backend, criterion, file}")
    e.add_argument("--out", required=True)
    e.add_argument("--elements", default="all")
    e.add_argument("--warmup", action="store_true")
    s = sub.add_parser("scaling")
    s.add_argument("--length", type=int, required=True)
    s.add_argument("--chunk", type=int, default=1000)
    s.add_argument("--backend", default="auto")
    s.add_argument("--criterion", default="activation2")
    s.add_argument("--elements", default="all")
    s.add_argument("--out", required=True)
    sa = sub.add_parser("scaling-api")
    sa.add_argument("--length", type=int, required=True)
    sa.add_argument("--backend", default="auto")
    sa.add_argument("--criterion", default="activation2")
    sa.add_argument("--elements", default="all")
    sa.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    import warnings

    warnings.simplefilter("ignore")  # solver chatter is not a result; statuses are counted
    res = {"build": cmd_build, "e2e": cmd_e2e, "scaling": cmd_scaling, "scaling-api": cmd_scaling_api}[a.cmd](a)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
