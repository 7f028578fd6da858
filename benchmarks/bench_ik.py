"""musclefit inverse kinematics (musclefit.ik): frames/s, accuracy of round trips, OpenSim side by side.

Usage::

    python benchmarks/bench_ik.py                  # everything, OpenSim 4.6 included (about a minute)
    python benchmarks/bench_ik.py --no-opensim     # without OpenSim's InverseKinematicsTool
    python benchmarks/bench_ik.py --repeats 7 --out DIR --name NAME

Writes ``<out>/<name>.json`` (every number) and ``<out>/<name>.md`` (the tables), by default
``benchmarks/results/ik_latest.{json,md}``.

What is measured (one BLAS/OpenMP thread, this process, the model loaded before the clock):

- ``trials``: :func:`musclefit.ik.read_landmarks` and :func:`musclefit.ik.inverse_kinematics` on
  shipped Seth 2019 landmark files (``datasets/sources/seth2019/markers``), on markers placed
  on each trial's opening static frames (the default; :func:`musclefit.ik.choose_placement`)
  and on the model's bony landmarks: wall and CPU time of the fit (medians of ``--repeats``
  runs; the read and the placement are timed apart), frames/s, iterations, marker RMS,
  contact gaps, flagged frames;
- ``placement_all``: every shipped trial, marker RMS on bony landmarks against placed markers;
- ``round trips``: landmarks of known postures (ABD01 through the rhythm girdle, its scapula
  on the thorax ellipsoid) with every ISB landmark and with the Seth set, noise-free and with
  2 mm Gaussian noise: posture error per bone (rotation angle), frames/s;
- ``long motion``: ABD01 repeated to 10,000 frames (each copy with its own 1 mm noise), one fit:
  frames/s and the process's peak memory;
- ``OpenSim``: OpenSim 4.6's InverseKinematicsTool on the Seth model in a child process
  (:func:`musclefit.crosscheck._opensim_ik.side_by_side`) on ABD01: its frames/s, marker RMS and
  the ISB angles of both tools side by side; on ABD21, FLX01 and FLX21 the marker RMS and the
  marker-built ISB angle differences.
"""
from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")  # one core: must precede numpy

import argparse  # noqa: E402
import warnings  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _bench_common import MOTIONS, machine_info, maxrss_mb, round_floats  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "results"
TRIALS = ("ABD01", "ABD21", "FLX01", "SHRUG01")
TARGET_FPS = 2000.0  # issue 12, part 2: frames/s on one core


def log(msg: str) -> None:
    print(f"[bench_ik {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def timed(fn, repeats: int):
    """(result of the last run, wall times, CPU times) of ``repeats`` runs."""
    wall, cpu = [], []
    out = None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return out, wall, cpu


def angle_deg(A, B):
    c = (np.trace(np.swapaxes(A, -1, -2) @ B, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def bench_trial(model, path: Path, repeats: int, placed: bool = True) -> dict:
    """IK of a shipped trial, timed: on markers placed on its opening static frames (the
    default of ``musclefit solve trial.trc``; the placement is timed apart) or on the model's
    bony landmarks."""
    from musclefit import ik

    ik.read_landmarks(model, path)  # warm-up: the first read imports scipy and builds the ISB axes
    inp, rw, _ = timed(lambda: ik.read_landmarks(model, path), repeats)
    pl, pw, _ = timed(lambda: ik.choose_placement(model, inp, "opening") if placed else None, repeats)
    lp = None if pl is None else pl.markers
    ik.inverse_kinematics(model, inp.positions, landmark_positions=lp)  # warm-up (first-touch allocations)
    res, wall, cpu = timed(lambda: ik.inverse_kinematics(model, inp.positions, time=inp.time, rows=inp.rows,
                                                         source=str(path), landmark_positions=lp), repeats)
    n = res.n_frames
    return dict(trial=path.stem, markers="placed on the opening frames" if placed else "bony landmarks",
                placement_s=float(np.median(pw)) if placed else None,
                placement_source=None if pl is None else pl.source,
                moved_mm=None if pl is None else {k: v * 1e3 for k, v in pl.moved_m.items()},
                frames=n, read_s=float(np.median(rw)), wall_s=float(np.median(wall)), cpu_s=float(np.median(cpu)),
                wall_s_all=wall, frames_per_s=n / float(np.median(wall)), frames_per_s_cpu=n / float(np.median(cpu)),
                iterations_median=float(np.median(res.iterations)), iterations_max=int(res.iterations.max()),
                iterations_mean=float(res.iterations.mean()), converged=int(res.converged.sum()),
                rms_median_mm=float(np.median(res.rms) * 1e3), rms_p95_mm=float(np.percentile(res.rms, 95) * 1e3),
                rms_max_mm=float(res.rms.max() * 1e3),
                marker_median_mm={m: float(np.nanmedian(res.marker_errors[:, k]) * 1e3)
                                  for k, m in enumerate(res.markers)},
                gap_max_m=float(np.abs(res.contact_gaps).max()), flagged=int(res.flagged.sum()),
                status={s: int((res.status == s).sum()) for s in sorted(set(res.status))})


def bench_round_trips(model, repeats: int) -> list[dict]:
    import musclefit
    from musclefit import ik
    from musclefit.kinematics import frames_from_motion

    frames, _ = frames_from_motion(model, musclefit.read_motion(MOTIONS / "ABD01.csv"), girdle="rhythm")
    R = frames.R
    ch = ik._chain(model)
    Rj = np.stack([R[:, 0], np.swapaxes(R[:, 0], 1, 2) @ R[:, 1], np.swapaxes(R[:, 1], 1, 2) @ R[:, 2]], axis=1)
    X = ch.evaluate(Rj, jac=False)["X"]
    sets = {"every ISB landmark (SC AC AA TS AI GH EL EM)": ik.FITTED_LANDMARKS[:-1],
            "the Seth 2019 set (AA TS AI GH EL ELEM)": ("AA", "TS", "AI", "GH", "EL", "ELEM")}
    out = []
    rng = np.random.default_rng(2012)
    for label, names in sets.items():
        clean = {n: X[:, ik.FITTED_LANDMARKS.index(n)] for n in names}
        for noise in (0.0, 0.002):
            lm = {k: v + rng.normal(0.0, noise, v.shape) if noise else v for k, v in clean.items()}
            res, wall, cpu = timed(lambda: ik.inverse_kinematics(model, lm), repeats)
            err = angle_deg(res.rotations, R)
            out.append(dict(landmarks=label, noise_mm=noise * 1e3, frames=res.n_frames,
                            frames_per_s=res.n_frames / float(np.median(wall)),
                            frames_per_s_cpu=res.n_frames / float(np.median(cpu)),
                            iterations_median=float(np.median(res.iterations)),
                            error_rms_deg=dict(zip(("clavicle", "scapula", "humerus"),
                                                   np.sqrt(np.mean(err ** 2, axis=0)).tolist())),
                            error_max_deg=dict(zip(("clavicle", "scapula", "humerus"), err.max(axis=0).tolist())),
                            rms_median_mm=float(np.median(res.rms) * 1e3),
                            gap_max_m=float(np.abs(res.contact_gaps).max()), converged=int(res.converged.sum())))
    return out


def bench_long(model, n_target: int = 10000) -> dict:
    from musclefit import ik
    from musclefit.sources import SETH_MARKERS

    inp = ik.read_landmarks(model, SETH_MARKERS / "ABD01.trc")
    reps = int(np.ceil(n_target / len(inp.time)))
    rng = np.random.default_rng(1)
    lm = {k: np.concatenate([v + (rng.normal(0, 0.001, v.shape) if i else 0.0) for i in range(reps)])[:n_target]
          for k, v in inp.positions.items()}
    rss0 = maxrss_mb()
    res, wall, cpu = timed(lambda: ik.inverse_kinematics(model, lm), 1)
    return dict(frames=res.n_frames, wall_s=wall[0], cpu_s=cpu[0], frames_per_s=res.n_frames / wall[0],
                frames_per_s_cpu=res.n_frames / cpu[0], peak_rss_mb=maxrss_mb(), peak_rss_before_mb=rss0,
                iterations_mean=float(res.iterations.mean()), converged=int(res.converged.sum()))


def bench_placement_all(model) -> list[dict]:
    """Every shipped trial: marker RMS with the bony landmarks against markers placed on the
    trial's opening static frames (the default), one fit each (not timed)."""
    from musclefit import ik
    from musclefit.sources import SETH_MARKERS

    out = []
    for path in sorted(SETH_MARKERS.glob("*.trc")):
        inp = ik.read_landmarks(model, path)
        row = dict(trial=path.stem, frames=len(inp.time))
        pl = ik.choose_placement(model, inp, "opening")
        row["static_frames"] = pl.source.split("opening frames ")[1]
        row["rigid_scapula"] = _rigid_scapula_gaps(model, pl.markers, inp.positions)
        for key, lp in (("bony", None), ("placed", pl.markers)):
            r = ik.inverse_kinematics(model, inp.positions, landmark_positions=lp)
            row[key] = dict(rms_median_mm=float(np.median(r.rms) * 1e3), rms_p95_mm=float(np.percentile(r.rms, 95) * 1e3),
                            rms_max_mm=float(r.rms.max() * 1e3), flagged=int(r.flagged.sum()),
                            jumps=int((r.status == "jump").sum()))
        out.append(row)
    return out


def _rigid_scapula_gaps(model, markers: dict, pos: dict) -> dict:
    """Where the measured markers put the scapula, with no chain: the placed AA, TS, AI fitted
    rigidly (Kabsch) frame by frame, and the distance of its contact points TS and AI from the
    thorax ellipsoid (outside > 0; along the normal, to first order) and of its AC centre from
    SC against the clavicle's length. What IK on the closed chain cannot meet shows here."""
    from musclefit import ik

    ch = ik._chain(model, markers)
    names = list(ik.FITTED_LANDMARKS)
    A = np.array([ch.points[names.index(m)] for m in ("AA", "TS", "AI")])
    B = np.stack([pos[m] for m in ("AA", "TS", "AI")], axis=1)  # (n, 3, 3)
    a0, b0 = A.mean(0), np.nanmean(B, axis=1)
    H = np.einsum("nki,kj->nij", B - b0[:, None], A - a0)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= d[:, None]
    R = U @ Vt
    o = b0 - np.einsum("nij,j->ni", R, a0)
    P = o[:, None] + np.einsum("nij,kj->nki", R, ch.contact)
    u = (P - ch.centre) / ch.radii
    grad = 2.0 * u / ch.radii
    gap = (np.sum(u * u, -1) - 1.0) / np.linalg.norm(grad, axis=-1)  # first-order distance
    ok = np.all(np.isfinite(gap), axis=1)
    gap, o = gap[ok], o[ok]
    clav = np.linalg.norm(o - ch.loc[0], axis=1) - np.linalg.norm(ch.loc[1])
    return dict(gap_p5_mm=float(np.percentile(gap, 5) * 1e3), gap_p95_mm=float(np.percentile(gap, 95) * 1e3),
                gap_abs_median_mm=float(np.median(np.abs(gap)) * 1e3),
                clavicle_abs_p95_mm=float(np.percentile(np.abs(clav), 95) * 1e3))


def _marker_isb_angles(model, markers: dict, q: np.ndarray) -> np.ndarray:
    """ISB angles (n, 6) deg, built as OpenSim's side is: from the model's (placed) markers at
    its solution (scapula: AA, TS, AI; humerus: GH, EL, EM with EM = 2 ELEM - EL), in the
    thorax frame."""
    from musclefit import ik
    from musclefit.kinematics import isb_axes
    from musclefit.motion.euler import decompose
    from musclefit.motion.frames import humerus_frame, scapula_frame

    ch = ik._chain(model, markers)
    X = ch.evaluate(ch.joint_rotations(q), jac=False)["X"]
    P = {n: X[:, k] for k, n in enumerate(ik.FITTED_LANDMARKS)}
    em = 2.0 * P["ELEM"] - P["EL"]
    th = np.broadcast_to(isb_axes(model)["thorax"], (len(q), 3, 3))
    rel = [np.einsum("nji,njk->nik", th, b.rotation) for b in (humerus_frame(P["GH"], P["EL"], em),
                                                               scapula_frame(P["AA"], P["TS"], P["AI"]))]
    h = decompose("YXY", rel[0])
    h[:, 1] = -h[:, 1]
    return np.degrees(np.column_stack([h, decompose("YXZ", rel[1])]))


def bench_opensim_trials(model, trials=("ABD21", "FLX01", "FLX21")) -> list[dict]:
    """OpenSim's IK and musclefit's default IK (markers placed on the opening frames) on more
    trials: marker RMS of both and the median differences of the marker-built ISB angles."""
    from musclefit import ik
    from musclefit.crosscheck import opensim_available
    from musclefit.crosscheck._opensim_ik import side_by_side, wrap_deg
    from musclefit.sources import SETH_MARKERS, SETH_OSIM, SETH_OSIM_2KG

    if not opensim_available():
        return []
    out = []
    for name in trials:
        trc = SETH_MARKERS / f"{name}.trc"
        pl = ik.choose_placement(model, ik.read_landmarks(model, trc), "opening")
        osim = SETH_OSIM_2KG if name[3] == "2" else SETH_OSIM
        with tempfile.TemporaryDirectory(prefix="musclefit_bench_ik_") as tmp:
            r = side_by_side(model, trc, osim, tmp, ik_kwargs=dict(landmark_positions=pl.markers))
        A = r["angles"]
        mk = _marker_isb_angles(model, pl.markers, r["ik"].coordinates)
        out.append(dict(trial=name, frames=len(r["time"]),
                        rms={k: dict(median_mm=float(np.median(r["rms"][k]) * 1e3),
                                     p95_mm=float(np.percentile(r["rms"][k], 95) * 1e3))
                             for k in ("opensim_moving", "musclefit")},
                        angles_median_abs_diff_deg={c: float(np.median(np.abs(wrap_deg(mk[:, j] - A["opensim"][:, j]))))
                                                    for j, c in enumerate(r["columns"])}))
    return out


def bench_opensim(model) -> dict:
    from musclefit.crosscheck import opensim_available
    from musclefit.crosscheck._opensim_ik import side_by_side, wrap_deg
    from musclefit.sources import SETH_IK, SETH_MARKERS, SETH_OSIM

    if not opensim_available():
        return dict(error="`import opensim` fails in a child process (pip install -e \".[test]\")")
    from musclefit import ik

    trc = SETH_MARKERS / "ABD01.trc"
    pl = ik.choose_placement(model, ik.read_landmarks(model, trc), "opening")
    with tempfile.TemporaryDirectory(prefix="musclefit_bench_ik_") as tmp:
        r = side_by_side(model, trc, SETH_OSIM, tmp, shipped_mot=SETH_IK / "ABD01.mot",
                         ik_kwargs=dict(landmark_positions=pl.markers))
    o = r["opensim"]
    n = len(r["time"])
    A = r["angles"]
    A["markers"] = _marker_isb_angles(model, pl.markers, r["ik"].coordinates)
    angles = {}
    for j, c in enumerate(r["columns"]):
        dm = np.abs(wrap_deg(A["markers"][:, j] - A["opensim"][:, j]))
        d = np.abs(wrap_deg(A["musclefit"][:, j] - A["opensim"][:, j]))
        f = np.abs(wrap_deg(A["file"][:, j] - A["opensim"][:, j]))
        angles[c] = dict(markers_median_abs_diff_deg=float(np.median(dm)),
                         markers_p95_abs_diff_deg=float(np.percentile(dm, 95)),
                         median_abs_diff_deg=float(np.median(d)), p95_abs_diff_deg=float(np.percentile(d, 95)),
                         max_abs_diff_deg=float(d.max()), file_vs_opensim_median_deg=float(np.median(f)),
                         musclefit_vs_shipped_median_deg=float(np.median(np.abs(wrap_deg(A["musclefit"][:, j]
                                                                                         - A["shipped"][:, j])))),
                         opensim_vs_shipped_median_deg=float(np.median(np.abs(wrap_deg(A["opensim"][:, j]
                                                                                       - A["shipped"][:, j])))),
                         opensim_range_deg=[float(A["opensim"][:, j].min()), float(A["opensim"][:, j].max())],
                         musclefit_range_deg=[float(A["musclefit"][:, j].min()), float(A["musclefit"][:, j].max())])
    rms = {k: dict(median_mm=float(np.median(v) * 1e3), p95_mm=float(np.percentile(v, 95) * 1e3),
                   max_mm=float(v.max() * 1e3)) for k, v in r["rms"].items()}
    return dict(frames=n, opensim_wall_s=o["wall_time_s"], opensim_frames_per_s=n / o["wall_time_s"],
                musclefit_wall_s=r["ik"].wall_time_s, musclefit_frames_per_s=n / r["ik"].wall_time_s,
                speedup=o["wall_time_s"] / r["ik"].wall_time_s, opensim_constraint_error_m=o["constraint_error"],
                tracked=o["tracked"], moving_markers=r["moving_markers"], rms=rms, angles=angles,
                placement=pl.source,
                sample_frames={str(i): dict(opensim=A["opensim"][i].tolist(), musclefit=A["musclefit"][i].tolist())
                               for i in (0, 300, 500, 700, 1000) if i < n})


def markdown(res: dict) -> str:
    m = res["machine"]
    L = ["# musclefit inverse kinematics benchmark", "",
         f"Run {m['date']} on {m['cpu']} ({m['cpus_available']} CPUs available, shared with other work; load average "
         f"at start {m['load_average_at_start']}), {m['os']}, Python {m['python']}, musclefit commit "
         f"{m['git_commit']}{' (tree modified)' if m['musclefit_tree_modified'] else ''}; BLAS/OpenMP threads "
         f"{m['threads']}. Model {res['model']}. Medians of {res['repeats']} runs; generated by "
         "`python benchmarks/bench_ik.py`; numbers are measured, never typed in.", "",
         f"## Shipped trials (target: {TARGET_FPS:.0f} frames/s on one core)", "",
         "| trial | markers fitted | frames | fit [s] wall / CPU | frames/s wall / CPU | iterations median / max | "
         "marker RMS median / 95 % / max [mm] | contact gap max [m] | flagged (of them jumps) | read [s] |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for t in res["trials"]:
        L.append(f"| {t['trial']} | {t['markers']} | {t['frames']} | {t['wall_s']:.3f} / {t['cpu_s']:.3f} | "
                 f"{t['frames_per_s']:.0f} / "
                 f"{t['frames_per_s_cpu']:.0f} | {t['iterations_median']:.0f} / {t['iterations_max']} | "
                 f"{t['rms_median_mm']:.1f} / {t['rms_p95_mm']:.1f} / {t['rms_max_mm']:.1f} | {t['gap_max_m']:.1e} | "
                 f"{t['flagged']} ({t['status'].get('jump', 0)}) | {t['read_s']:.2f} |")
    pls = [t for t in res["trials"] if t["placement_s"] is not None]
    L += ["", "Per-marker median error [mm]: " + "; ".join(
        f"{t['trial']} ({'placed' if t['placement_s'] is not None else 'bony'}): "
        + ", ".join(f"{k} {v:.1f}" for k, v in t["marker_median_mm"].items()) for t in res["trials"]), ""]
    if pls:
        L += ["Placement on the opening static frames (OpenSim's MarkerPlacer: IK of their mean, markers moved to "
              "the measured positions in their bones' frames) took " + ", ".join(
                  f"{t['trial']} {t['placement_s'] * 1e3:.0f} ms" for t in pls) + "; markers moved by " + "; ".join(
                  f"{t['trial']}: " + ", ".join(f"{k} {v:.0f}" for k, v in t["moved_mm"].items()) + " mm"
                  for t in pls) + ".", ""]
    L += ["The DAS4 model is not the subject's (unscaled, and its bony AA, TS, AI lie 20-60 mm from the trials' "
          "markers). Fitting the bony landmarks, every frame exceeds the default 20 mm threshold, and in the "
          "abductions two scapula postures some 30-60 deg apart fit about equally well at a few frames, where the "
          "fit goes over from one to the other (status `jump`). With placed markers the static frames fit to the "
          "markers' jitter and the error grows with elevation, where the closed chain on DAS4's ellipsoid cannot "
          "follow them.", ""]
    if res.get("placement_all"):
        L += ["## Bony landmarks against placed markers, every shipped trial", "",
              "| trial | frames | static frames used | bony: RMS median / 95 % / max [mm], flagged | placed: RMS median "
              "/ 95 % / max [mm], flagged | markers' rigid scapula: TS/AI gap 5 % / 95 % [mm], SC-AC minus clavicle "
              "95 % of abs [mm] |", "|---|---|---|---|---|---|"]
        for t in res["placement_all"]:
            b, p, g = t["bony"], t["placed"], t["rigid_scapula"]
            L.append(f"| {t['trial']} | {t['frames']} | {t['static_frames']} | {b['rms_median_mm']:.1f} / "
                     f"{b['rms_p95_mm']:.1f} / {b['rms_max_mm']:.1f}, {b['flagged']} | {p['rms_median_mm']:.1f} / "
                     f"{p['rms_p95_mm']:.1f} / {p['rms_max_mm']:.1f}, {p['flagged']} | {g['gap_p5_mm']:.0f} / "
                     f"{g['gap_p95_mm']:.0f}, {g['clavicle_abs_p95_mm']:.0f} |")
        L += ["", "The last column is where the markers themselves put the scapula, without the chain: the placed "
              "AA, TS, AI fitted rigidly each frame. Its contact points then lie that far inside (< 0) or outside the "
              "thorax ellipsoid, and its AC centre that far from the clavicle's reach. IK holds TS and AI on the "
              "ellipsoid and AC on the clavicle, so those frames cannot fit: the residual is the markers' disagreement "
              "with a rigid scapula gliding on DAS4's ellipsoid (skin or tracker motion over the scapula, and a thorax "
              "that is not the subject's), not a solver failure.", ""]
    L += [
        "## Round trips (ABD01 postures, rhythm girdle on the ellipsoid)", "",
        "| landmarks | noise [mm] | frames/s wall / CPU | posture error RMS [deg] clavicle / scapula / humerus | "
        "max [deg] | marker RMS median [mm] | gap max [m] |", "|---|---|---|---|---|---|---|"]
    for r in res["round_trips"]:
        e, x = r["error_rms_deg"], r["error_max_deg"]
        L.append(f"| {r['landmarks']} | {r['noise_mm']:g} | {r['frames_per_s']:.0f} / {r['frames_per_s_cpu']:.0f} | "
                 f"{e['clavicle']:.4f} / {e['scapula']:.4f} / {e['humerus']:.4f} | {x['clavicle']:.3f} / "
                 f"{x['scapula']:.3f} / {x['humerus']:.3f} | {r['rms_median_mm']:.3g} | {r['gap_max_m']:.1e} |")
    L += ["", "Without a clavicle landmark (the Seth set) the clavicle's twist about its SC-AC line is not measured: "
          "IK holds it at the least rotation from the reference posture, so the clavicle's error there is the "
          "rhythm's twist, not a fitting error.", ""]
    lg = res["long"]
    L += ["## Long motion", "", f"{lg['frames']} frames (ABD01 repeated, 1 mm noise a copy), one call: "
          f"{lg['wall_s']:.2f} s wall, {lg['cpu_s']:.2f} s CPU, {lg['frames_per_s']:.0f} frames/s "
          f"({lg['frames_per_s_cpu']:.0f} CPU), {lg['iterations_mean']:.1f} iterations a frame, peak RSS of the "
          f"process {lg['peak_rss_mb']:.0f} MB ({lg['peak_rss_before_mb']:.0f} MB before).", ""]
    o = res.get("opensim") or {}
    L += ["## OpenSim 4.6 InverseKinematicsTool, side by side (ABD01)", ""]
    if "error" in o:
        L += [f"Not run: {o['error']}", ""]
    elif o:
        L += [f"OpenSim on the Seth 2019 subject model (ScapulothoracicJoint, AC point constraint enforced: largest "
              f"violation {o['opensim_constraint_error_m']:.1e} m), tracking {', '.join(o['tracked'])} (weight 1): "
              f"{o['frames']} frames in {o['opensim_wall_s']:.2f} s ({o['opensim_frames_per_s']:.0f} frames/s, child "
              f"process). musclefit on its DAS4 model, fitting {', '.join(o['moving_markers'])} placed on "
              f"{o['placement']}: "
              f"{o['musclefit_wall_s']:.2f} s ({o['musclefit_frames_per_s']:.0f} frames/s), {o['speedup']:.0f}x "
              "faster.", "",
              "| marker RMS per frame [mm] | median | 95 % | max |", "|---|---|---|---|"]
        labels = {"opensim": "OpenSim run here (weights 1), all its tracked markers",
                  "opensim_moving": "OpenSim run here, the markers musclefit fits",
                  "shipped": "shipped ABD01.mot replayed, all tracked markers",
                  "shipped_moving": "shipped ABD01.mot, the markers musclefit fits", "musclefit": "musclefit"}
        for k, v in o["rms"].items():
            L.append(f"| {labels[k]} | {v['median_mm']:.1f} | {v['p95_mm']:.1f} | {v['max_mm']:.1f} |")
        L += ["", "| ISB angle | musclefit's markers - OpenSim, median / 95 % of abs [deg] | musclefit's bones - "
              "OpenSim, median / 95 % / max of abs [deg] | musclefit's bones - shipped, median "
              "[deg] | OpenSim - shipped, median [deg] | file's own ISB angles - OpenSim, median [deg] | OpenSim range "
              "[deg] | musclefit range [deg] |", "|---|---|---|---|---|---|---|---|"]
        for c, v in o["angles"].items():
            L.append(f"| {c} | {v['markers_median_abs_diff_deg']:.1f} / {v['markers_p95_abs_diff_deg']:.1f} | "
                     f"{v['median_abs_diff_deg']:.1f} / {v['p95_abs_diff_deg']:.1f} / "
                     f"{v['max_abs_diff_deg']:.1f} | {v['musclefit_vs_shipped_median_deg']:.1f} | "
                     f"{v['opensim_vs_shipped_median_deg']:.1f} | {v['file_vs_opensim_median_deg']:.1f} | "
                     f"{v['opensim_range_deg'][0]:.0f} to {v['opensim_range_deg'][1]:.0f} | "
                     f"{v['musclefit_range_deg'][0]:.0f} to {v['musclefit_range_deg'][1]:.0f} |")
        L += ["", "Angles: humerothoracic ISB YXY (plane, elevation positive up, axial), scapulothoracic ISB YXZ "
              "(y protraction, x upward rotation, z tilt); OpenSim's from its model's markers at its solution "
              "(EpM included); musclefit's two ways: from its placed markers at its solution, built as OpenSim's "
              "(EpM = 2 ELEM - EL), and from its fitted bones' ISB frames (its bony landmarks). The two models "
              "differ, so these are differences, not errors.", ""]
    if res.get("opensim_trials"):
        cols = list(res["opensim_trials"][0]["angles_median_abs_diff_deg"])
        L += ["## OpenSim's IK and musclefit's default IK on more trials", "",
              "Marker RMS per frame, median / 95 % [mm], of the markers musclefit fits (OpenSim on the Seth 2019 "
              "subject model, the 2 kg one for the x2 trials; musclefit on DAS4, markers placed on the trial's opening "
              "frames), and the median absolute difference of the ISB angles built from each tool's markers at its "
              "solution [deg]:", "",
              "| trial | frames | OpenSim RMS | musclefit RMS | " + " | ".join(cols) + " |",
              "|---|---|---|---|" + "---|" * len(cols)]
        for t in res["opensim_trials"]:
            o_, m_ = t["rms"]["opensim_moving"], t["rms"]["musclefit"]
            L.append(f"| {t['trial']} | {t['frames']} | {o_['median_mm']:.1f} / {o_['p95_mm']:.1f} | "
                     f"{m_['median_mm']:.1f} / {m_['p95_mm']:.1f} | "
                     + " | ".join(f"{t['angles_median_abs_diff_deg'][c]:.1f}" for c in cols) + " |")
        L.append("")
    L.append(f"Total wall time {res['total_wall_s']:.0f} s.")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs of each fit; the median is reported (default 5)")
    ap.add_argument("--no-opensim", action="store_true", help="leave out OpenSim's InverseKinematicsTool")
    ap.add_argument("--out", default=None, help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--name", default="ik_latest", help="file stem (default ik_latest)")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    from musclefit.motion.trc import TrcHeaderWarning

    warnings.simplefilter("ignore", TrcHeaderWarning)  # ABD21.trc's NumFrames (read in full, as documented)

    import musclefit
    from musclefit.sources import SETH_MARKERS

    t0 = time.perf_counter()
    model = musclefit.load_model()
    res = dict(machine=machine_info(), model=model.name, repeats=a.repeats, target_frames_per_s=TARGET_FPS)
    res["trials"] = []
    for placed in (True, False):
        for name in TRIALS:
            log(f"trial {name}, {'placed markers' if placed else 'bony landmarks'}")
            res["trials"].append(bench_trial(model, SETH_MARKERS / f"{name}.trc", a.repeats, placed=placed))
            t = res["trials"][-1]
            log(f"  {t['frames_per_s']:.0f} frames/s wall ({t['frames_per_s_cpu']:.0f} CPU), RMS median "
                f"{t['rms_median_mm']:.1f} mm")
    log("placement, every shipped trial")
    res["placement_all"] = bench_placement_all(model)
    log("round trips")
    res["round_trips"] = bench_round_trips(model, a.repeats)
    log("long motion")
    res["long"] = bench_long(model)
    if not a.no_opensim:
        log("OpenSim side by side")
        res["opensim"] = bench_opensim(model)
        log("OpenSim side by side, more trials")
        res["opensim_trials"] = bench_opensim_trials(model)
    res["total_wall_s"] = time.perf_counter() - t0
    res = round_floats(res)
    (out / f"{a.name}.json").write_text(json.dumps(res, indent=1) + "\n")
    md = markdown(res)
    (out / f"{a.name}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
