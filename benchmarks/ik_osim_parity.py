"""Marker IK on the Seth 2019 model (musclefit.ik_osim) against OpenSim's own IK of the same trials.

Usage::

    python benchmarks/ik_osim_parity.py                   # ABD01 ABD21 FLX01 FLX21, every frame
    python benchmarks/ik_osim_parity.py --quick           # ABD01 only, fewer repeats (a smoke run)
    python benchmarks/ik_osim_parity.py --trials ABD01 SHRUG01 --repeats 7 --out DIR --name NAME

Writes ``<out>/<name>.json`` (every number) and ``<out>/<name>.md`` (the tables), by default
``benchmarks/results/ik_osim_parity.{json,md}``. Needs no OpenSim: OpenSim's solutions are the
shipped ``datasets/sources/seth2019/ik/<trial>.mot`` (byte-identical to the study's published
IK), and its marker errors are computed with musclefit's kinematics of the same model
(``musclefit.model.osim_kinematics``, equal to OpenSim 4.6's to 1e-15 m).

What is measured (this process pinned to one core, one BLAS/OpenMP thread):

- ``parity``: :func:`musclefit.ik_osim.osim_inverse_kinematics` with the study's IK objective
  (:func:`musclefit.ik_osim.belli2023_setup`: the marker weights and scapula coordinate tasks of
  the rmr-solver scripts) on every frame of each trial; coordinates side by side with
  OpenSim's (RMS and max difference, deg / mm), marker errors of both solutions (per frame RMS
  and max: median and 95th percentile; per marker RMS), the objective of both, the AC gap of
  both, OpenSim's first-order optimality error (projected gradient), and where Newton's method
  started from OpenSim's solution ends (``basin``);
- ``objectives``: the same trials with weights 1 and no coordinate tasks (the default), and with
  the study's weights without its coordinate tasks: how far each is from OpenSim's solution;
- ``weak direction``: at our solution, the weakest direction of the reduced (Gauss-Newton)
  Hessian and how much of OpenSim's difference from ours lies along it;
- ``round trip``: markers of known postures (a smooth motion through random postures inside the
  range the shipped trials span, projected onto the AC constraint), noise-free and with 2 mm
  Gaussian noise per axis: coordinate errors;
- ``speed``: the IK alone (``timing['solve_s']``: the frame-to-frame solve, not reading the file
  nor building the functions), frames/s, compiled (C, cached) and interpreted (CasADi's
  virtual machine); the first call in the process and the median of ``--repeats`` calls; the
  compile time, in a fresh cache folder.
"""
from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")  # one thread: must precede numpy
os.environ.setdefault("MUSCLEFIT_BACKGROUND_COMPILE", "0")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _bench_common import machine_info, round_floats  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "results"
TRIALS = ("ABD01", "ABD21", "FLX01", "FLX21")
TARGET_FPS = 2000.0  # issue 12: frames/s on one core
NOISE_M = 0.002


def log(msg: str) -> None:
    print(f"[ik_osim_parity {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def pin_one_core() -> int | None:
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[0]})
        return cpus[0]
    except (AttributeError, OSError):
        return None


def is_translation(name: str) -> bool:
    return name.startswith("ground_thorax_t")


def scaled(names, d: np.ndarray) -> np.ndarray:
    """Coordinate differences in deg (rotations) or mm (translations)."""
    tr = np.array([is_translation(c) for c in names])
    return np.where(tr, d * 1e3, np.degrees(d))


def unit(name: str) -> str:
    return "mm" if is_translation(name) else "deg"


def stats(x) -> dict:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def opensim_q(trial: str, names) -> np.ndarray:
    from musclefit.motion import read_motion
    from musclefit.sources import SETH_IK, SETH_OSIM

    mot = read_motion(SETH_IK / f"{trial}.mot", model=str(SETH_OSIM))
    return np.stack([np.asarray(mot.coordinates[c], float) for c in names], axis=1)


def compare_coordinates(names, q_ours, q_os) -> dict:
    d = scaled(names, q_ours - q_os)
    return {c: {"unit": unit(c), "rms": float(np.sqrt(np.mean(d[:, k] ** 2))), "max": float(np.abs(d[:, k]).max())}
            for k, c in enumerate(names)}


def basin_check(ik, q_os: np.ndarray, iters: int = 30) -> dict:
    """Newton's method (the solver's own steps) from OpenSim's solution of every frame: where it
    ends, against our solution."""
    s = ik.solver
    fns, _ = s.functions(None, 0)
    newton = fns["newton"]
    N = len(q_os)
    qf = q_os[:, list(s.free)].copy()
    lam = np.zeros((N, s.n_con))
    P = ik.measured
    m = np.where(np.isfinite(P), P, 0.0).reshape(N, -1)
    W = ik.weights
    f = newton.map(N)
    qfix = q_os[0].copy()
    steps = None
    for _ in range(iters):
        out = f(qf.T, lam.T, qfix, m.T, W.T, s.task_weight, s.task_value)
        qf = np.array(out[0], float).T
        lam = np.array(out[1], float).T.reshape(N, s.n_con)
        steps = np.array(out[2], float).ravel()
        if steps.max() < 1e-12:
            break
    q_end = s.full_q(qf, qfix)
    d = np.abs(scaled(s.coordinate_names, q_end - ik.q)).max(axis=1)
    return {"max_diff_from_ours": float(d.max()), "frames_elsewhere_0.01": int((d > 0.01).sum()),
            "last_step_max": float(steps.max()), "n_frames": N}


def weak_direction(ik, q_os: np.ndarray, every: int = 5) -> dict:
    """At our solution: the reduced Gauss-Newton Hessian's weakest direction (in the tangent
    space of the constraints), its dominant coordinates, and the share of the difference
    OpenSim - ours (in free coordinates, rad and m) along it."""
    from musclefit.ik_osim import _null_space

    s = ik.solver
    rows = np.arange(0, ik.n_frames, every)
    shares, lam_min, lam_max, dom = [], [], [], {}
    P = ik.measured
    for i in rows:
        m = np.where(np.isfinite(P[i]), P[i], 0.0).ravel()
        _F, _g, _H, Hgn, _C, A, _X = s._lin(ik.q[i, list(s.free)], np.zeros(s.n_con), ik.q[i], m, ik.weights[i])
        Z = _null_space(A)
        ev, V = np.linalg.eigh(Z.T @ Hgn @ Z)
        v = Z @ V[:, 0]
        d = (q_os[i] - ik.q[i])[list(s.free)]
        dz = Z @ (Z.T @ d)  # the tangent part (OpenSim is on the constraint to 1e-6 m)
        nd = np.linalg.norm(dz)
        shares.append(float(abs(v @ dz) / nd) if nd > 0 else np.nan)
        lam_min.append(float(ev[0]))
        lam_max.append(float(ev[-1]))
        top = np.argsort(-np.abs(v))[:2]
        key = "+".join(s.coordinate_names[s.free[k]] for k in sorted(top))
        dom[key] = dom.get(key, 0) + 1
    return {"frames": len(rows), "share_of_difference_along_weakest": stats(shares),
            "weakest_eigenvalue": stats(lam_min), "largest_eigenvalue": stats(lam_max),
            "weakest_direction_dominant_coordinates": dict(sorted(dom.items(), key=lambda kv: -kv[1]))}


def parity_trial(trial: str, setup, compiled) -> tuple[dict, object]:
    from musclefit.ik_osim import osim_inverse_kinematics
    from musclefit.sources import SETH_MARKERS, SETH_OSIM

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ABD21/FLX21: NumFrames one short in the header (read_trc says so)
        ik = osim_inverse_kinematics(SETH_OSIM, SETH_MARKERS / f"{trial}.trc", setup=setup, compiled=compiled)
    q_os = opensim_q(trial, ik.coordinate_names)
    if q_os.shape != ik.q.shape:
        raise RuntimeError(f"{trial}: OpenSim's solution has {q_os.shape[0]} frames, the markers {ik.n_frames}")
    ev = ik.evaluate(q_os)
    rel = (ev["objective"] - ik.objective) / ik.objective
    q_on = ik.solver.project_constraints(q_os)  # OpenSim's solution put on the AC constraint (min-norm)
    rel_on = (ik.evaluate(q_on)["objective"] - ik.objective) / ik.objective
    same = np.all(np.diff(q_os, axis=0) == 0, axis=1)
    out = {
        "frames": ik.n_frames,
        "coordinates": compare_coordinates(ik.coordinate_names, ik.q, q_os),
        "markers": list(ik.markers),
        "marker_rms_per_frame": {"ours": stats(ik.rms * 1e3), "opensim": stats(ev["rms"] * 1e3)},
        "marker_max_per_frame": {"ours": stats(ik.max * 1e3), "opensim": stats(ev["max"] * 1e3)},
        "marker_rms_per_marker": {mk: {"ours": float(np.sqrt(np.nanmean(ik.marker_errors[:, k] ** 2)) * 1e3),
                                       "opensim": float(np.sqrt(np.nanmean(ev["errors"][:, k] ** 2)) * 1e3)}
                                  for k, mk in enumerate(ik.markers)},
        "objective": {"ours_median": float(np.median(ik.objective)), "opensim_median": float(np.median(ev["objective"])),
                      "opensim_minus_ours_relative": stats(rel),
                      "frames_opensim_lower_by_more_than_1e-9": int((rel < -1e-9).sum()),
                      "frames_opensim_lower_at_all": int((rel < 0).sum()),
                      "opensim_lower_min_relative": float(rel.min()),
                      "on_constraint_opensim_minus_ours_relative": stats(rel_on),
                      "on_constraint_frames_opensim_lower_by_more_than_1e-9": int((rel_on < -1e-9).sum()),
                      "on_constraint_min_relative": float(rel_on.min()),
                      "projection_moved_max": float(np.abs(q_on - q_os).max())},
        "projected_gradient": {"ours": stats(ik.evaluate(ik.q)["projected_gradient"]),
                               "opensim": stats(ev["projected_gradient"])},
        "constraint_gap_m": {"ours": stats(ik.constraint_error), "opensim": stats(ev["constraint"])},
        "opensim_frames_equal_to_previous": int(same.sum()),
        "flagged": int(ik.flagged.sum()),
        "status": {k: int(v) for k, v in zip(*np.unique(ik.status.astype(str), return_counts=True))},
        "out_of_range": {c: int(v.sum()) for c, v in ik.out_of_range.items()},
        "iterations": {"median": float(np.median(ik.iterations)), "max": int(ik.iterations.max())},
        "held": list(ik.held),
    }
    out["basin"] = basin_check(ik, q_os)
    out["weak_direction"] = weak_direction(ik, q_os)
    return out, ik


def objectives_trial(trial: str, compiled) -> dict:
    """Distance from OpenSim's solution of three objectives."""
    from musclefit.ik_osim import belli2023_setup, osim_inverse_kinematics
    from musclefit.sources import SETH_MARKERS, SETH_OSIM

    study = belli2023_setup()
    cfgs = {"weights 1, no coordinate tasks (default)": {},
            "study weights, no coordinate tasks": {"weights": study.marker_weights},
            "study weights + coordinate tasks (belli2023_setup)": {"setup": study}}
    out = {}
    for name, kw in cfgs.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ik = osim_inverse_kinematics(SETH_OSIM, SETH_MARKERS / f"{trial}.trc", compiled=compiled, **kw)
        q_os = opensim_q(trial, ik.coordinate_names)
        cmp_ = compare_coordinates(ik.coordinate_names, ik.q, q_os)
        out[name] = {"coordinates": cmp_, "marker_rms_median_mm": float(np.median(ik.rms) * 1e3)}
    return out


def round_trip(compiled, seed: int = 1, n_frames: int = 600, n_keys: int = 6) -> dict:
    from scipy.interpolate import CubicSpline

    from musclefit.ik_osim import OsimIKSolver, osim_inverse_kinematics
    from musclefit.osim import read_osim
    from musclefit.sources import SETH_OSIM

    model = read_osim(SETH_OSIM)
    names = ("gu", "centelbow", "EpL", "centpxt8", "centijc7", "ij", "ts", "aa", "ai")
    s = OsimIKSolver(model, names)
    box = np.vstack([opensim_q(t, s.coordinate_names) for t in ("ABD01", "ABD21", "FLX01", "FLX21", "SHRUG01")])
    lo, hi = box.min(axis=0), box.max(axis=0)
    rng = np.random.default_rng(seed)
    q0 = s.kin.default_q()
    keys = np.array([q0] + [lo + rng.random(len(q0)) * (hi - lo) for _ in range(n_keys)])
    keys[:, list(s.held)] = q0[list(s.held)]
    Q = CubicSpline(np.arange(len(keys)), keys, axis=0)(np.linspace(0, len(keys) - 1, n_frames))
    Q = s.project_constraints(Q)
    X = s.marker_positions(Q)
    out = {"frames": n_frames, "key_postures": n_keys, "seed": seed,
           "box_deg_or_mm": {c: [float(v) for v in scaled([c], np.array([[lo[k]], [hi[k]]]).T)[0]] for k, c in
                             enumerate(s.coordinate_names)},
           "held": [s.coordinate_names[j] for j in s.held]}
    for label, noise in (("noise-free", 0.0), (f"{NOISE_M * 1e3:g} mm noise per axis", NOISE_M)):
        rn = np.random.default_rng(seed + 1)
        mk = {n: X[:, k] + (rn.normal(0.0, noise, X[:, k].shape) if noise else 0.0) for k, n in enumerate(names)}
        ik = osim_inverse_kinematics(model, mk, compiled=compiled)
        d = scaled(s.coordinate_names, ik.q - Q)
        out[label] = {"coordinates": {c: {"unit": unit(c), "rms": float(np.sqrt(np.mean(d[:, k] ** 2))),
                                          "max": float(np.abs(d[:, k]).max())}
                                      for k, c in enumerate(s.coordinate_names)},
                      "marker_rms_median_mm": float(np.median(ik.rms) * 1e3), "flagged": int(ik.flagged.sum()),
                      "iterations_median": float(np.median(ik.iterations))}
    return out


def speed(trials, repeats: int, compiled_ok: bool, interpreted: bool) -> dict:
    from musclefit.ik_osim import belli2023_setup, osim_inverse_kinematics
    from musclefit.sources import SETH_MARKERS, SETH_OSIM

    out = {}
    modes = ([True] if compiled_ok else []) + ([False] if interpreted else [])
    for comp in modes:
        key = "compiled" if comp else "interpreted"
        rows = {}
        tot_n, tot_first, tot_med = 0, 0.0, 0.0
        for t in trials:
            times = []
            for r in range(repeats if comp else max(1, repeats // 2)):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    ik = osim_inverse_kinematics(SETH_OSIM, SETH_MARKERS / f"{t}.trc", setup=belli2023_setup(),
                                                 compiled=comp)
                if ik.compiled != comp:
                    raise RuntimeError(f"asked for compiled={comp}, got {ik.compiled}")
                times.append(ik.timing["solve_s"])
            n = ik.n_frames
            rows[t] = {"frames": n, "first_call_s": times[0], "median_s": float(np.median(times[1:] or times)),
                       "frames_per_s_first": n / times[0], "frames_per_s_median": n / float(np.median(times[1:] or times)),
                       "total_call_s_last": ik.timing["total_s"]}
            tot_n += n
            tot_first += times[0]
            tot_med += float(np.median(times[1:] or times))
        out[key] = {"trials": rows, "frames": tot_n, "frames_per_s_median": tot_n / tot_med,
                    "frames_per_s_first_calls": tot_n / tot_first}
    return out


def write_md(doc: dict, path: Path) -> None:
    L = []
    a = L.append
    a("# Marker IK on the Seth 2019 model: musclefit.ik_osim against OpenSim's IK")
    a("")
    a(f"Written by `benchmarks/ik_osim_parity.py` on {doc['machine'].get('date', '')} "
      f"({doc['machine'].get('cpu', '')}; pinned to CPU {doc['pinned_cpu']}, one BLAS thread); "
      f"{doc['wall_s']:.0f} s; load average at the start {doc['load_average_at_start'][0]:.2f} (a shared "
      "machine: times vary by up to 2x between runs). No number here is typed in.")
    a("")
    a("OpenSim's solution: `datasets/sources/seth2019/ik/<trial>.mot` (the study's published IK, "
      "Belli et al. 2023). Its marker errors, objective and AC gap are computed with musclefit's "
      "kinematics of the same model (equal to OpenSim 4.6 to 1e-15 m). Ours: "
      "`osim_inverse_kinematics(SETH_OSIM, trc, setup=belli2023_setup())`, every frame: the study's marker "
      "weights (ij, gu, EpL, centelbow, centijc7, centpxt8 1; ai, ts, aa 0.5: rmr-solver "
      "`ExperimentalData/IK setup files/IKSetup_2019.xml`) and its coordinate tasks (scapula_abduction, "
      "scapula_elevation, scapula_winging 1e-4, scapula_upward_rot 2e-4, towards the model's defaults: "
      "`main_analyse_dataset.m` via `RMR_analysis.m`; `Results/IK solutions/SO_autogenerated_IK_setup.xml`). "
      "The 2 kg trials were solved by the study on `..._2kgWeight.osim`, whose kinematics and markers are "
      f"those of the no-weight model (largest difference {doc['model_2kg_vs_0kg_kinematics']:.1e}).")
    a("")
    a("## Coordinates side by side (ours - OpenSim, every frame)")
    a("")
    trials = list(doc["parity"])
    a("| coordinate | unit | " + " | ".join(f"{t} RMS | {t} max" for t in trials) + " |")
    a("|---|---|" + "---|---|" * len(trials))
    names = list(doc["parity"][trials[0]]["coordinates"])
    for c in names:
        cells = []
        for t in trials:
            v = doc["parity"][t]["coordinates"][c]
            cells += [f"{v['rms']:.3f}", f"{v['max']:.3f}"]
        a(f"| {c} | {unit(c)} | " + " | ".join(cells) + " |")
    a("")
    a("## Marker errors side by side (mm)")
    a("")
    a("| trial | frames | per-frame RMS median: ours / OpenSim | RMS p95: ours / OpenSim | per-frame max median: "
      "ours / OpenSim | max p95: ours / OpenSim | largest: ours / OpenSim |")
    a("|---|---|---|---|---|---|---|")
    for t in trials:
        p = doc["parity"][t]
        r, m = p["marker_rms_per_frame"], p["marker_max_per_frame"]
        a(f"| {t} | {p['frames']} | {r['ours']['median']:.3f} / {r['opensim']['median']:.3f} | "
          f"{r['ours']['p95']:.3f} / {r['opensim']['p95']:.3f} | {m['ours']['median']:.3f} / "
          f"{m['opensim']['median']:.3f} | {m['ours']['p95']:.3f} / {m['opensim']['p95']:.3f} | "
          f"{m['ours']['max']:.3f} / {m['opensim']['max']:.3f} |")
    a("")
    a("Per marker RMS over the trial (mm), ours / OpenSim:")
    a("")
    mks = doc["parity"][trials[0]]["markers"]
    a("| trial | " + " | ".join(mks) + " |")
    a("|---|" + "---|" * len(mks))
    for t in trials:
        pm = doc["parity"][t]["marker_rms_per_marker"]
        a(f"| {t} | " + " | ".join(f"{pm[k]['ours']:.2f} / {pm[k]['opensim']:.2f}" for k in mks) + " |")
    a("")
    a("## Why they differ")
    a("")
    a("| trial | objective F median: ours / OpenSim | OpenSim - ours (relative): median / max | frames OpenSim "
      "lower (> 1e-9 rel.): as published / put on the AC constraint (min rel.) | projected gradient median / max: "
      "ours ; OpenSim | AC gap max (m): ours / OpenSim | "
      "Newton from OpenSim's solution ends at ours (max diff, deg or mm) | OpenSim frames equal to the previous |")
    a("|---|---|---|---|---|---|---|---|")
    for t in trials:
        p = doc["parity"][t]
        o, g, c, b = p["objective"], p["projected_gradient"], p["constraint_gap_m"], p["basin"]
        a(f"| {t} | {o['ours_median']:.4e} / {o['opensim_median']:.4e} | "
          f"{o['opensim_minus_ours_relative']['median']:.1e} / {o['opensim_minus_ours_relative']['max']:.1e} | "
          f"{o['frames_opensim_lower_by_more_than_1e-9']} (min {o['opensim_lower_min_relative']:.1e}) / "
          f"{o['on_constraint_frames_opensim_lower_by_more_than_1e-9']} (min {o['on_constraint_min_relative']:.1e}) | "
          f"{g['ours']['median']:.0e} / {g['ours']['max']:.0e} ; "
          f"{g['opensim']['median']:.1e} / {g['opensim']['max']:.2e} | {c['ours']['max']:.0e} / "
          f"{c['opensim']['max']:.1e} | {b['max_diff_from_ours']:.1e} | {p['opensim_frames_equal_to_previous']} |")
    a("")
    a("Weakest direction of the reduced Gauss-Newton Hessian at our solution (every 5th frame): "
      "its dominant coordinates, and the share of OpenSim's difference from ours along it:")
    a("")
    a("| trial | dominant coordinates (frames) | share along it: median / p95 | weakest / largest eigenvalue "
      "(median) |")
    a("|---|---|---|---|")
    for t in trials:
        w = doc["parity"][t]["weak_direction"]
        dom = ", ".join(f"{k} ({v})" for k, v in list(w["weakest_direction_dominant_coordinates"].items())[:2])
        a(f"| {t} | {dom} | {w['share_of_difference_along_weakest']['median']:.2f} / "
          f"{w['share_of_difference_along_weakest']['p95']:.2f} | {w['weakest_eigenvalue']['median']:.1e} / "
          f"{w['largest_eigenvalue']['median']:.1e} |")
    a("")
    a("The objective (how OpenSim defines it, see `musclefit/ik_osim.py`): which one reproduces OpenSim "
      "(RMS of ours - OpenSim over every frame, deg; largest over the rotations and over the translations, mm):")
    a("")
    a("| trial | objective | largest rotation RMS (deg) | coordinate | largest translation RMS (mm) | marker RMS median (mm) |")
    a("|---|---|---|---|---|---|")
    for t, cfgs in doc["objectives"].items():
        for name, v in cfgs.items():
            rot = {c: x["rms"] for c, x in v["coordinates"].items() if not is_translation(c)}
            tr = {c: x["rms"] for c, x in v["coordinates"].items() if is_translation(c)}
            cmax = max(rot, key=rot.get)
            a(f"| {t} | {name} | {rot[cmax]:.3f} | {cmax} | {max(tr.values()):.3f} | {v['marker_rms_median_mm']:.2f} |")
    a("")
    a("## Round trip (synthetic markers of known postures)")
    a("")
    rt = doc["round_trip"]
    a(f"{rt['frames']} frames, a smooth motion (cubic spline) from the model's default posture through "
      f"{rt['key_postures']} random postures inside the box the shipped trials' OpenSim IK spans (ABD01, ABD21, "
      "FLX01, FLX21, SHRUG01), each frame projected onto the AC constraint (minimum-norm); the markers of the "
      f"files (9); weights 1, no coordinate tasks. Not determined by any marker, held at the default: "
      f"{', '.join(rt['held'])} (no marker on the ulna, radius or hand).")
    a("")
    labels = [k for k in rt if isinstance(rt[k], dict) and "coordinates" in rt[k]]
    a("| coordinate | unit | " + " | ".join(f"{k}: RMS | max" for k in labels) + " |")
    a("|---|---|" + "---|---|" * len(labels))
    for c in rt[labels[0]]["coordinates"]:
        cells = []
        for k in labels:
            v = rt[k]["coordinates"][c]
            cells += [f"{v['rms']:.2e}" if v["rms"] < 1e-3 else f"{v['rms']:.3f}",
                      f"{v['max']:.2e}" if v["max"] < 1e-3 else f"{v['max']:.3f}"]
        a(f"| {c} | {unit(c)} | " + " | ".join(cells) + " |")
    a("")
    a("| case | marker RMS median (mm) | flagged | iterations median |")
    a("|---|---|---|---|")
    for k in labels:
        a(f"| {k} | {rt[k]['marker_rms_median_mm']:.3f} | {rt[k]['flagged']} | {rt[k]['iterations_median']:.0f} |")
    a("")
    a("## Speed (the IK alone, one core)")
    a("")
    sp = doc["speed"]
    a(f"Target: {TARGET_FPS:.0f} frames/s. Compile (once per model and marker set; cached): "
      f"{doc['compile_s']:.1f} s in a fresh cache folder; loading the cached library: {doc['load_cached_s']:.2f} s.")
    a("")
    a("| mode | trial | frames | first call (s) | median of later calls (s) | frames/s (first) | frames/s (median) |")
    a("|---|---|---|---|---|---|---|")
    for mode, v in sp.items():
        for t, r in v["trials"].items():
            a(f"| {mode} | {t} | {r['frames']} | {r['first_call_s']:.3f} | {r['median_s']:.3f} | "
              f"{r['frames_per_s_first']:.0f} | {r['frames_per_s_median']:.0f} |")
        a(f"| {mode} | all | {v['frames']} | | | {v['frames_per_s_first_calls']:.0f} | {v['frames_per_s_median']:.0f} |")
    a("")
    path.write_text("\n".join(L) + "\n", encoding="utf-8")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", nargs="+", default=list(TRIALS))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--name", default="ik_osim_parity")
    ap.add_argument("--quick", action="store_true", help="ABD01 only, 2 repeats")
    ap.add_argument("--no-compile", action="store_true", help="interpreted only (no C compiler)")
    args = ap.parse_args(argv)
    if args.quick:
        args.trials, args.repeats = ["ABD01"], 2
    t0 = time.perf_counter()
    cpu = pin_one_core()
    cache = tempfile.mkdtemp(prefix="ik_osim_bench_cache_")
    os.environ["MUSCLEFIT_CACHE"] = cache  # a fresh cache: the compile is timed
    from musclefit.ik_osim import _SOLVERS, belli2023_setup, osim_inverse_kinematics
    from musclefit.model.osim_kinematics import OsimKinematics
    from musclefit.osim import read_osim
    from musclefit.sources import SETH_MARKERS, SETH_OSIM, SETH_OSIM_2KG

    doc: dict = {"machine": machine_info(), "pinned_cpu": cpu, "trials": args.trials, "repeats": args.repeats,
                 "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    # the 2 kg model's kinematics
    k0, k2 = OsimKinematics(read_osim(SETH_OSIM)), OsimKinematics(read_osim(SETH_OSIM_2KG))
    rng = np.random.default_rng(0)
    diff = 0.0
    for _ in range(5):
        q = k0.default_q() + rng.normal(0, 0.3, k0.n_q)
        a_, b_ = k0.evaluate_poses(q), k2.evaluate_poses(q)
        diff = max(diff, max(float(np.abs(a_[b][0] - b_[b][0]).max() + np.abs(a_[b][1] - b_[b][1]).max()) for b in a_))
    m0, m2 = read_osim(SETH_OSIM), read_osim(SETH_OSIM_2KG)
    diff = max(diff, max(float(np.abs(np.subtract(m0.markers[k].location, m2.markers[k].location)).max())
                         for k in m0.markers))
    doc["model_2kg_vs_0kg_kinematics"] = diff
    compiled = not args.no_compile
    # compile time (fresh cache), then the cached load
    log("compiling the frame solver (fresh cache folder)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ik = osim_inverse_kinematics(SETH_OSIM, SETH_MARKERS / f"{args.trials[0]}.trc", setup=belli2023_setup(),
                                     compiled=compiled)
    doc["compile_s"] = ik.timing["setup_s"]
    _SOLVERS.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ik = osim_inverse_kinematics(SETH_OSIM, SETH_MARKERS / f"{args.trials[0]}.trc", setup=belli2023_setup(),
                                     compiled=compiled)
    doc["load_cached_s"] = ik.timing["setup_s"]
    doc["compiled_library"] = str(ik.solver.compiled_library)
    _SOLVERS.clear()  # the speed section starts from a fresh solver: its first call includes the chunk set-up
    log("speed")
    doc["speed"] = speed(args.trials, args.repeats, compiled, True)
    log("parity")
    doc["parity"] = {}
    for t in args.trials:
        doc["parity"][t], _ = parity_trial(t, belli2023_setup(), compiled)
        log(f"  {t}: done")
    log("objectives")
    doc["objectives"] = {t: objectives_trial(t, compiled) for t in args.trials}
    log("round trip")
    doc["round_trip"] = round_trip(compiled)
    doc["wall_s"] = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    doc = round_floats(doc)
    (args.out / f"{args.name}.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    write_md(doc, args.out / f"{args.name}.md")
    sp = doc["speed"]
    for mode, v in sp.items():
        print(f"{mode}: {v['frames']} frames, {v['frames_per_s_median']:.0f} frames/s (median calls), "
              f"{v['frames_per_s_first_calls']:.0f} frames/s (first calls); target {TARGET_FPS:.0f}")
    for t, p in doc["parity"].items():
        worst = max(p["coordinates"].items(), key=lambda kv: kv[1]["rms"])
        print(f"{t}: largest coordinate RMS difference {worst[0]} {worst[1]['rms']:.3f} {worst[1]['unit']}; marker RMS "
              f"median ours {p['marker_rms_per_frame']['ours']['median']:.3f} mm, OpenSim "
              f"{p['marker_rms_per_frame']['opensim']['median']:.3f} mm")
    print(f"wrote {args.out / (args.name + '.md')} and .json ({doc['wall_s']:.0f} s)")
    import shutil

    shutil.rmtree(cache, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
