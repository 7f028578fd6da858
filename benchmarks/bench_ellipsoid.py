"""A cheaper ellipsoid section, measured: fewer steps of the wrapping-plane search.

Usage::

    python benchmarks/bench_ellipsoid.py [--steps 3 2 1 0] [--rounds 6] [--out DIR] [--no-opensim]

The 12 serratus anterior elements of DAS4 wrap over the thorax ellipsoid; their path is the
shortest planar section, found by ``plane_steps`` parabolic steps on the plane angle
(:func:`musclefit.wrapping.wrap_ellipsoid`, 3 steps shipped). That search is about half of
the compiled geometry's instructions, and the geometry is the largest stage of a frame. This
script measures what fewer steps would buy and cost, on the real model and trials:

- **speed**: the compiled geometry's time per frame (the batch stage of ``statics.assemble``
  on the whole trial, as ``benchmarks/run.py`` times it) and end to end, file to results file
  (``read_motion`` + ``solve_motion`` + ``Results.to_csv``, default path), ABD01 and ABD21.
  Each variant runs in its own process, the variants in turn in every round (the order
  reversed every other round), so that they share the machine's spells; the medians over the
  rounds are reported, with each round's ratio to the shipped 3 steps;
- **accuracy of the length**: the 12 serratus lengths at 60 random postures inside the
  coordinate ranges (those of ``tests/test_model_opensim.py``) against a converged search
  (12 steps) and against OpenSim 4.6 (its "hybrid" ellipsoid path, when the optional
  ``opensim`` package is installed);
- **what changes in the results**: the muscle forces and the GH joint force of every frame of
  both trials, default path, against those of the shipped 3 steps.

A variant is made by setting ``wrap_ellipsoid``'s default ``plane_steps`` in its child
process, each with its own empty model cache (the cache key does not see that setting), so
that nothing is written to the user's cache. Writes ``<out>/ellipsoid_latest.json`` and
``.md`` (default ``benchmarks/results``); numbers are measured, never typed in.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
from _bench_common import TRIALS, machine_info, now_utc, single_thread_env  # noqa: E402

SHIPPED = 3
CONVERGED = 12          # steps of the reference search (d = 0.2 / 4^k: 0.2 / 4^11 = 5e-8 rad)
N_POSTURES = 60
SEED = 20261213         # the postures of tests/test_model_opensim.py
PASSES = 5              # end-to-end passes per process (the median is kept)
GEOMETRY_PASSES = 11    # passes of the geometry stage per process (the median is kept)


# --------------------------------------------------------------------------- child
def _set_steps(steps: int) -> None:
    import musclefit.wrapping.single as single

    d = list(single.wrap_ellipsoid.__defaults__)
    d[-1] = int(steps)                   # (quadrant, plane_steps)
    single.wrap_ellipsoid.__defaults__ = tuple(d)


def _postures(model) -> np.ndarray:
    R = model.coordinate_ranges()
    return np.random.default_rng(SEED).uniform(R[:, 0], R[:, 1], size=(N_POSTURES, 9))


def _serratus(model) -> np.ndarray:
    return np.array([any(w == "serr_ant" for w, _ in m.wraps) for m in model.muscles])


def child_build(steps: int, out: Path, compiled: bool) -> dict:
    """Build (and compile) the model with ``steps``; its serratus lengths at the postures and,
    compiled, both trials' forces and GH force."""
    import musclefit

    _set_steps(steps)
    t0 = time.perf_counter()
    model = musclefit.load_model(compiled=compiled)
    build_s = time.perf_counter() - t0
    ell = _serratus(model)
    q = _postures(model)
    L = np.array([np.asarray(model.muscle_lengths(qq)).ravel()[ell] for qq in q])
    import casadi as ca
    from musclefit.model import _merged

    merged = _merged(model.functions["geometry"])      # what the C code is generated from
    ops = [merged.instruction_id(k) for k in range(merged.n_instructions())]
    libm = {n: ops.count(getattr(ca, f"OP_{n.upper()}")) for n in ("sin", "cos", "acos", "atan2")}
    res = dict(steps=steps, build_s=build_s, compiled=bool(model.evaluator.compiled),
               instructions=int(merged.n_instructions()), libm=libm,
               serratus=[n for n, e in zip(model.element_names, ell) if e],
               coordinates=list(model.coordinate_names))
    arrays = dict(L=L, q=q)
    if compiled:
        for trial, t in TRIALS.items():
            r = musclefit.solve_motion(model, musclefit.read_motion(t["csv"]))
            tab = r.table
            arrays[f"{trial}_F"] = tab[[c for c in tab.columns if c.startswith("force.")]].to_numpy(float)
            arrays[f"{trial}_gh"] = tab["gh.magnitude"].to_numpy(float)
            arrays[f"{trial}_optimal"] = (tab["status"] == "optimal").to_numpy()
    np.savez(out, **arrays)
    return res


def child_time(steps: int) -> dict:
    """The geometry stage and the end-to-end rate of both trials (the model from its cache)."""
    import musclefit
    from musclefit import kinematics, statics

    _set_steps(steps)
    model = musclefit.load_model()
    if not model.evaluator.compiled:
        raise RuntimeError("the compiled geometry was not found in the variant's cache")
    out = {}
    with tempfile.TemporaryDirectory(prefix="musclefit_bench_ell_") as tmp:
        for trial, t in TRIALS.items():
            motion = musclefit.read_motion(t["csv"])
            frames, _ = kinematics.frames_from_motion(model, motion)
            geo = []
            for _ in range(GEOMETRY_PASSES):
                geo.append(statics.assemble(model, frames).timings["geometry"] / frames.n)
            musclefit.solve_motion(model, motion[0:2])          # first-call costs, untimed
            passes = []
            for _ in range(PASSES):
                t0 = time.perf_counter()
                res = musclefit.solve_motion(model, musclefit.read_motion(t["csv"]))
                res.to_csv(Path(tmp) / f"{trial}.csv")
                passes.append(time.perf_counter() - t0)
            n = motion.n_frames
            out[trial] = dict(frames=n, geometry_ms=float(np.median(geo)) * 1e3,
                              e2e_fps=n / float(np.median(passes)))
    return out


# --------------------------------------------------------------------------- parent
def _child(args: list, cache: Path, timeout: float = 1800.0) -> dict:
    env = single_thread_env()
    env["MUSCLEFIT_CACHE"] = str(cache)
    env["MUSCLEFIT_BACKGROUND_COMPILE"] = "0"
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-12:])
        raise RuntimeError(f"child {args[:2]} failed (exit {proc.returncode}):\n{tail}")
    return json.loads(lines[-1])


def _stats(a) -> dict:
    a = np.abs(np.asarray(a, float)).ravel()
    a = a[np.isfinite(a)]
    return dict(median_mm=float(np.median(a)) * 1e3, p99_mm=float(np.percentile(a, 99)) * 1e3,
                max_mm=float(a.max()) * 1e3)


def _opensim_lengths(q: np.ndarray, coordinates: list, names: list) -> np.ndarray | None:
    from musclefit.crosscheck import opensim_available, opensim_muscle_geometry
    from musclefit.sources import DAS4_OSIM

    if not opensim_available():
        return None
    ref = opensim_muscle_geometry(DAS4_OSIM, coordinates, q, muscles=names)
    return np.asarray(ref["length"], float)


def _fmt(x, nd=3) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.{nd}g}" if abs(x) < 1e4 else f"{x:,.0f}"
    return str(x)


def report(res: dict) -> str:
    m = res["machine"]
    lines = [
        "# A cheaper ellipsoid section: fewer plane-search steps",
        "",
        f"Run {res['date']} on {m['cpu']} ({m['cpus_available']} CPUs available, shared; load average at start "
        f"{m['load_average_at_start']}), Python {m['python']}, musclefit commit {m['git_commit']}; one BLAS thread. "
        f"Total wall time {res['wall_s']:.0f} s. Generated by `python benchmarks/bench_ellipsoid.py`; numbers "
        "are measured, never typed in.",
        "",
        f"Model das4_shoulder (103 elements, the 12 serratus anterior elements over the thorax ellipsoid); "
        f"{SHIPPED} steps is what musclefit ships. Speed: {res['rounds']} rounds, each variant in its own process "
        f"in every round (order reversed every other round), each process the median of {GEOMETRY_PASSES} "
        f"passes of the geometry and {PASSES} end to end; the table gives the medians over the rounds and the median of the rounds' ratios to "
        f"{SHIPPED} steps (> 1: faster). Lengths: {N_POSTURES} random postures (those of "
        f"`tests/test_model_opensim.py`), against a converged search ({CONVERGED} steps) and OpenSim 4.6. "
        "Results: every frame of ABD01 and ABD21 (default path), forces and GH force against those of "
        f"{SHIPPED} steps. Instructions: the geometry's, common subexpressions merged (what its C code is "
        "generated from), with its calls of sin, cos (the compiler pairs most of them into sincos), acos and "
        "atan2, which are most of its time.",
        "",
        "| steps | geometry instructions (sin, cos, acos, atan2) | geometry ms/frame ABD01 | ratio | end to end frames/s ABD01 | ratio | "
        "ABD21 | ratio | serratus L vs converged: median / max mm | vs OpenSim: median / 99th pct mm | "
        "max abs dF N (ABD01 / ABD21) | max abs dGH N | statuses changed |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for v in res["variants"]:
        s = v["speed"]
        conv, osim = v["length_vs_converged"], v.get("length_vs_opensim")
        d = v.get("results_vs_shipped", {})
        lines.append(
            f"| {v['steps']} | {v['instructions']:,} ({', '.join(str(x) for x in v['libm'].values())}) | {_fmt(s['ABD01']['geometry_ms'])} | "
            f"{_fmt(s['ratio_geometry_ABD01'])} | {_fmt(s['ABD01']['e2e_fps'])} | {_fmt(s['ratio_e2e_ABD01'])} | "
            f"{_fmt(s['ABD21']['e2e_fps'])} | {_fmt(s['ratio_e2e_ABD21'])} | "
            f"{_fmt(conv['median_mm'])} / {_fmt(conv['max_mm'])} | "
            + (f"{_fmt(osim['median_mm'])} / {_fmt(osim['p99_mm'])}" if osim else "not run")
            + f" | {_fmt(d.get('ABD01_dF'))} / {_fmt(d.get('ABD21_dF'))} | "
            f"{_fmt(max(d.get('ABD01_dgh', 0.0), d.get('ABD21_dgh', 0.0)))} | {d.get('statuses_changed', 0)} |")
    conv = res.get("converged_vs_opensim")
    lines += ["",
              f"The converged search ({CONVERGED} steps) against OpenSim: "
              + (f"median {_fmt(conv['median_mm'])} mm, 99th percentile {_fmt(conv['p99_mm'])} mm, "
                 f"largest {_fmt(conv['max_mm'])} mm (OpenSim's plane is not the shortest one, and its "
                 "iteration can jump to a backward tangent point: `musclefit/wrapping/single.py`)."
                 if conv else "not run (the optional opensim package is not installed)."),
              "",
              "Per-round speeds (frames/s end to end, ABD01 / ABD21; geometry ms/frame, ABD01):",
              ""]
    for v in res["variants"]:
        rr = "; ".join(f"{r['ABD01']['e2e_fps']:,.0f} / {r['ABD21']['e2e_fps']:,.0f}, "
                       f"{r['ABD01']['geometry_ms']:.4f}" for r in v["rounds"])
        lines.append(f"- {v['steps']} steps: {rr}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, nargs="+", default=[3, 2, 1, 0],
                    help="plane-search steps to compare (default 3 2 1 0; 3 is what musclefit ships)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--no-opensim", action="store_true", help="skip the comparison with OpenSim 4.6")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        import warnings

        warnings.simplefilter("ignore")
        what, steps = a.child[0], int(a.child[1])
        out = child_build(steps, Path(a.child[2]), a.child[3] == "compiled") if what == "build" \
            else child_time(steps)
        print(json.dumps(out))
        return 0

    steps = list(dict.fromkeys([SHIPPED] + list(a.steps)))
    t_start = time.perf_counter()
    info = machine_info()
    root = Path(tempfile.mkdtemp(prefix="musclefit_bench_ellipsoid_"))
    try:
        caches = {s: root / f"cache_{s}" for s in steps}
        built, arrays = {}, {}
        for s in steps:
            print(f"building and compiling the model with {s} steps ...", flush=True)
            built[s] = _child(["build", s, root / f"v{s}.npz", "compiled"], caches[s])
            arrays[s] = dict(np.load(root / f"v{s}.npz"))
        print(f"the converged search ({CONVERGED} steps), interpreted ...", flush=True)
        _child(["build", CONVERGED, root / "conv.npz", "interpreted"], root / "cache_conv")
        conv = dict(np.load(root / "conv.npz"))
        names = built[SHIPPED]["serratus"]
        Losim = None if a.no_opensim else _opensim_lengths(arrays[SHIPPED]["q"], built[SHIPPED]["coordinates"], names)
        rounds = {s: [] for s in steps}
        for r in range(a.rounds):
            order = steps if r % 2 == 0 else steps[::-1]
            for s in order:
                print(f"round {r + 1}/{a.rounds}: {s} steps", flush=True)
                rounds[s].append(_child(["time", s], caches[s]))
        variants = []
        for s in steps:
            med = {t: {k: float(np.median([x[t][k] for x in rounds[s]])) for k in ("geometry_ms", "e2e_fps")}
                   for t in TRIALS}
            speed = dict(med)
            for t in TRIALS:
                speed[f"ratio_e2e_{t}"] = float(np.median([x[t]["e2e_fps"] / y[t]["e2e_fps"]
                                                           for x, y in zip(rounds[s], rounds[SHIPPED])]))
                speed[f"ratio_geometry_{t}"] = float(np.median([y[t]["geometry_ms"] / x[t]["geometry_ms"]
                                                                for x, y in zip(rounds[s], rounds[SHIPPED])]))
            v = dict(steps=s, instructions=built[s]["instructions"], libm=built[s]["libm"], build_s=built[s]["build_s"],
                     compiled=built[s]["compiled"], speed=speed, rounds=rounds[s],
                     length_vs_converged=_stats(arrays[s]["L"] - conv["L"]))
            if Losim is not None:
                v["length_vs_opensim"] = _stats(arrays[s]["L"] - Losim)
            ref, mine = arrays[SHIPPED], arrays[s]
            d = {}
            for t in TRIALS:
                both = ref[f"{t}_optimal"] & mine[f"{t}_optimal"]
                d[f"{t}_dF"] = float(np.abs(mine[f"{t}_F"][both] - ref[f"{t}_F"][both]).max(initial=0.0))
                d[f"{t}_dgh"] = float(np.abs(mine[f"{t}_gh"][both] - ref[f"{t}_gh"][both]).max(initial=0.0))
            d["statuses_changed"] = int(sum((ref[f"{t}_optimal"] != mine[f"{t}_optimal"]).sum() for t in TRIALS))
            v["results_vs_shipped"] = d
            variants.append(v)
        res = dict(date=now_utc(), machine=info, rounds=a.rounds, variants=variants,
                   converged_vs_opensim=None if Losim is None else _stats(conv["L"] - Losim),
                   wall_s=time.perf_counter() - t_start)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ellipsoid_latest.json").write_text(json.dumps(res, indent=1) + "\n")
    md = report(res)
    (out / "ellipsoid_latest.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MUSCLEFIT_BACKGROUND_COMPILE", "0")
    sys.exit(main())
