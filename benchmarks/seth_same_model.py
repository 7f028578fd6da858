"""musclefit against OpenSim 4.6's StaticOptimization on the same model: the Seth 2019 shoulder.

    python benchmarks/seth_same_model.py [--trials ABD01 ABD21 FLX01 FLX21]

Reads OpenSim's results for each trial from ``benchmarks/results/seth_opensim_so/<TRIAL>.csv.gz``
(written by ``benchmarks/seth_opensim_so.py``, which documents in that folder's README exactly
which problem OpenSim solves), solves the same frames with musclefit on the same ``.osim``
model (``musclefit.load_model(<the model OpenSim used>)``, at the coordinates OpenSim used:
its ``q.*`` columns), and writes ``benchmarks/results/seth_same_model.md`` and ``.json``.

Configurations (all quasi-static, against OpenSim's ``quasistatic`` mode; the ``dynamic`` row
shows what OpenSim's own inertia terms change):

``same problem``
    OpenSim's criterion and bounds: sum of squared activations, activation in [0.01, 1]
    (Millard's minimum activation), no passive force (OpenSim's SO leaves it out: a muscle's
    force is its activation times ``calcInextensibleTendonActiveFiberForce``), no GH cone;
    musclefit's own force-length curve (De Groote et al. 2016) and pennation.
``OpenSim's strengths``
    the same, with each muscle's strength per frame taken from OpenSim (its ``capacity.*``
    columns): what is left is the statics and the geometry.
``no minimum activation``, ``GH cone``, ``musclefit defaults``
    activation in [0, 1] (musclefit's default), the GH stability cone (musclefit's extra
    constraint), both: what each changes.
``passive``
    ``same problem`` with musclefit's passive force-length curve in the bounds: the force
    OpenSim's SO does not count.

Per configuration: muscle forces against OpenSim's (RMS and largest difference over every
muscle and frame both solved, correlation, the muscles that differ most), the GH force's
magnitude (RMS, largest, correlation, peaks), and time per frame measured in this run
(musclefit: building the frames, geometry and assembly, and the solve, per frame) beside
OpenSim's steady time per frame from its own run (``<TRIAL>.json``; the machine and the day
differ, the ratio is indicative).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks._bench_common import machine_info, now_utc  # noqa: E402

SO_DIR = ROOT / "benchmarks" / "results" / "seth_opensim_so"
OUT_MD = ROOT / "benchmarks" / "results" / "seth_same_model.md"
OUT_JSON = ROOT / "benchmarks" / "results" / "seth_same_model.json"
MIN_ACTIVATION = 0.01


def _frames(model, table):
    coords = {c[2:]: table[c].to_numpy(float) for c in table.columns if c.startswith("q.")}
    motion = types.SimpleNamespace(coordinates=coords, n_frames=len(table), source="OpenSim's coordinates",
                                   time=table["time"].to_numpy(float), hand_load_kg=None)
    return model.frames_from_motion(motion, 0.0)


def _solve(model, frames, *, strengths=None, min_activation=MIN_ACTIVATION, gh_cone=False, passive=False):
    """Every frame through musclefit's own assembly and front door (as the pipeline does),
    with the muscles' bounds as the configuration says. Returns forces, GH, status, times."""
    from musclefit import statics
    from musclefit.optim import ProblemBatch, solve_many

    t0 = time.perf_counter()
    asm = statics.assemble(model, frames, passive=passive)
    t1 = time.perf_counter()
    k = model.n_elements
    scale, pas = asm.scale, asm.passive
    if strengths is not None:
        scale, pas = strengths, np.zeros_like(strengths)
    lb, ub = asm.lb.copy(), asm.ub.copy()
    lb[:, :k] = pas + min_activation * scale
    ub[:, :k] = pas + scale
    asm = dataclasses.replace(asm, scale=scale, passive=pas, lb=lb, ub=ub)
    batch = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4, gh_cone=gh_cone)
    sols = list(solve_many(batch, "activation2", "auto"))
    t2 = time.perf_counter()
    F = np.array([s.x[:k] if s.x is not None else np.full(k, np.nan) for s in sols])
    gh = np.array([s.x[asm.layout.gh] if s.x is not None else np.full(3, np.nan) for s in sols])
    ok = np.array([s.status == "optimal" for s in sols])
    res = np.array([np.abs(asm.A[j] @ s.x - asm.b[j]).max() if s.x is not None else np.nan
                    for j, s in enumerate(sols)])
    return dict(F=F, gh=np.linalg.norm(gh, axis=1), ok=ok, residual=np.nanmax(res),
                assemble_ms=1e3 * (t1 - t0) / frames.n, solve_ms=1e3 * (t2 - t1) / frames.n)


def _compare(names, F, F_os, gh, gh_os, both):
    d = (F - F_os)[both]
    per = np.sqrt(np.mean(d ** 2, axis=0))
    worst = np.argsort(-per)[:4]
    dg = (gh - gh_os)[both]
    return dict(frames=int(both.sum()), force_rms_N=float(np.sqrt(np.mean(d ** 2))),
                force_max_N=float(np.abs(d).max()),
                force_corr=float(np.corrcoef(F[both].ravel(), F_os[both].ravel())[0, 1]),
                worst=[(names[i], float(per[i])) for i in worst],
                gh_rms_N=float(np.sqrt(np.mean(dg ** 2))), gh_max_N=float(np.abs(dg).max()),
                gh_mean_N=float(np.mean(dg)),
                gh_corr=float(np.corrcoef(gh[both], gh_os[both])[0, 1]),
                gh_peak_N=float(np.max(gh[both])), gh_peak_opensim_N=float(np.max(gh_os[both])))


def run_trial(trial: str) -> dict:
    import pandas as pd

    import musclefit

    table = pd.read_csv(SO_DIR / f"{trial}.csv.gz")
    info = json.loads((SO_DIR / f"{trial}.json").read_text())
    model_path = ROOT / info["model"]
    t0 = time.perf_counter()
    model = musclefit.load_model(model_path)
    load_s = time.perf_counter() - t0
    names = model.element_names
    out = {"trial": trial, "model": info["model"], "model_build_s": load_s}
    qs = table[table["mode"] == "quasistatic"].reset_index(drop=True)
    dy = table[table["mode"] == "dynamic"].reset_index(drop=True)
    F_os = qs[[f"force.{e}" for e in names]].to_numpy(float)
    gh_os = qs["gh.magnitude"].to_numpy(float)
    ok_os = qs["solved"].to_numpy(bool)
    t0 = time.perf_counter()
    frames = _frames(model, qs)
    out["frames_ms"] = 1e3 * (time.perf_counter() - t0) / len(qs)
    strengths = qs[[f"capacity.{e}" for e in names]].to_numpy(float)
    configs = {"same problem": dict(), "OpenSim's strengths": dict(strengths=strengths),
               "no minimum activation": dict(min_activation=0.0), "GH cone": dict(gh_cone=True),
               "musclefit defaults": dict(min_activation=0.0, gh_cone=True), "passive": dict(passive=True)}
    out["frames"] = len(qs)
    out["opensim_solved"] = int(ok_os.sum())
    out["opensim_steady_ms"] = 1e3 * float(info["summary"]["quasistatic"]["steady_time_per_frame_s"]) \
        if isinstance(info.get("summary"), dict) else math.nan
    # OpenSim's GH force against musclefit's glenoid cone (the constraint OpenSim's SO lacks)
    from musclefit import statics

    asm = statics.assemble(model, frames)
    gvec = qs[[f"gh.force_on_humerus.in_thorax.{a}" for a in "xyz"]].to_numpy(float)
    g = np.einsum("nij,nj->ni", asm.glenoid_axes, gvec)
    cw = np.einsum("nij,nj->ni", asm.cone, gvec)
    with np.errstate(divide="ignore", invalid="ignore"):
        stab = np.where(g[:, 2] > 0, np.hypot(cw[:, 1], cw[:, 2]) / g[:, 2], np.inf)
    out["opensim_outside_cone"] = int(np.sum(stab[ok_os] > 1.0))
    out["opensim_worst_stability"] = float(np.max(stab[ok_os]))
    out["configs"] = {}
    for label, kw in configs.items():
        r = _solve(model, frames, **kw)
        both = ok_os & r["ok"]
        c = _compare(names, r["F"], F_os, r["gh"], gh_os, both)
        c.update(solved=int(r["ok"].sum()), residual=float(r["residual"]), assemble_ms=r["assemble_ms"],
                 solve_ms=r["solve_ms"])
        out["configs"][label] = c
    # what OpenSim's own inertia terms change (its dynamic against its quasi-static run)
    F_dy = dy[[f"force.{e}" for e in names]].to_numpy(float)
    both = ok_os & dy["solved"].to_numpy(bool)
    out["opensim_dynamic_vs_quasistatic"] = _compare(names, F_dy, F_os, dy["gh.magnitude"].to_numpy(float),
                                                     gh_os, both)
    return out


def _md(results: list[dict], env: dict) -> str:
    L = ["# musclefit against OpenSim 4.6 StaticOptimization on the same model (Seth 2019)", "",
         f"`python benchmarks/seth_same_model.py`, {env.get('date', '')}; OpenSim's side from "
         "`benchmarks/seth_opensim_so.py` (`seth_opensim_so/README.md`: the problem it solves). "
         "Quasi-static, every frame, at the coordinates OpenSim used; forces in N.", ""]
    L += ["| trial | configuration | solved (musclefit / OpenSim / frames) | force RMS | force max | force r | "
          "GH RMS | GH mean diff | GH max | GH r | GH peak (mf / OpenSim) | most different muscles (RMS) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for label, c in r["configs"].items():
            worst = ", ".join(f"{n} {v:.1f}" for n, v in c["worst"][:3])
            L.append(f"| {r['trial']} | {label} | {c['solved']} / {r['opensim_solved']} / {r['frames']} | "
                     f"{c['force_rms_N']:.2f} | {c['force_max_N']:.1f} | {c['force_corr']:.4f} | {c['gh_rms_N']:.1f} | "
                     f"{c['gh_mean_N']:+.1f} | {c['gh_max_N']:.1f} | {c['gh_corr']:.4f} | "
                     f"{c['gh_peak_N']:.0f} / {c['gh_peak_opensim_N']:.0f} | {worst} |")
        c = r["opensim_dynamic_vs_quasistatic"]
        L.append(f"| {r['trial']} | OpenSim dynamic vs its quasi-static | - | {c['force_rms_N']:.2f} | "
                 f"{c['force_max_N']:.1f} | {c['force_corr']:.4f} | {c['gh_rms_N']:.1f} | {c['gh_mean_N']:+.1f} | "
                 f"{c['gh_max_N']:.1f} | {c['gh_corr']:.4f} | - | - |")
    L += ["", "OpenSim's GH force against musclefit's glenoid stability cone (its SO has no such constraint): "
          + "; ".join(f"{r['trial']} {r['opensim_outside_cone']} of {r['opensim_solved']} frames outside "
                      f"(worst ratio {r['opensim_worst_stability']:.2f})" for r in results) + "."]
    L += ["", "Time per frame (ms): musclefit measured here (frames from coordinates + geometry and assembly + "
          "solve, `same problem`; the geometry of an .osim model is evaluated interpreted); OpenSim's "
          "steady SO time per frame from its own run.", "",
          "| trial | musclefit frames | geometry + assembly | solve | musclefit total | OpenSim SO | ratio |",
          "|---|---|---|---|---|---|---|"]
    for r in results:
        c = r["configs"]["same problem"]
        tot = r["frames_ms"] + c["assemble_ms"] + c["solve_ms"]
        L.append(f"| {r['trial']} | {r['frames_ms']:.3f} | {c['assemble_ms']:.3f} | {c['solve_ms']:.3f} | {tot:.2f} | "
                 f"{r['opensim_steady_ms']:.0f} | {r['opensim_steady_ms'] / tot:.0f}x |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", nargs="+", default=["ABD01", "ABD21", "FLX01", "FLX21"])
    a = ap.parse_args(argv)
    have = [t for t in a.trials if (SO_DIR / f"{t}.csv.gz").is_file()]
    missing = sorted(set(a.trials) - set(have))
    if missing:
        print(f"no OpenSim results for {', '.join(missing)} in {SO_DIR}: run benchmarks/seth_opensim_so.py "
              "first (needs opensim); comparing the others", file=sys.stderr)
    if not have:
        return 1
    results = [run_trial(t) for t in have]
    env = dict(machine_info(), date=now_utc())
    OUT_JSON.write_text(json.dumps({"environment": env, "trials": results}, indent=1))
    text = _md(results, env)
    OUT_MD.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
