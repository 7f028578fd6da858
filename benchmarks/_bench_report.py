"""Targets and the Markdown report of a benchmark run (from the JSON result alone)."""
from __future__ import annotations

from _bench_common import QUADRATIC, TARGETS

from musclefit.model import COMPILE_FLAGS


def _f(v, fmt="{:.3g}", none="–"):
    if v is None:
        return none
    try:
        return fmt.format(v)
    except (TypeError, ValueError):
        return str(v)


def _row(cells):
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(head, rows):
    return "\n".join([_row(head), _row(["---"] * len(head))] + [_row(r) for r in rows])


def _miss(measured, target, higher_is_better):
    """(met, factor): factor > 1 is how many times the target is missed."""
    if measured is None:
        return None, None
    if higher_is_better:
        return measured >= target, (target / measured if measured > 0 else float("inf"))
    return measured <= target, (measured / target if target > 0 else float("inf"))


def _ok_sections(res: dict) -> dict:
    """The result with failed sections (``{"error": ...}``) emptied, so tables skip them."""
    return {k: ({} if isinstance(v, dict) and "error" in v else v) for k, v in res.items()}


def targets(res: dict) -> list[dict]:
    """Each target (issues 7 and 14) beside the measured value and by how much it is met or missed."""
    res = _ok_sections(res)
    out = []

    def add(what, measured, target, unit, higher, detail):
        met, fac = _miss(measured, target, higher)
        out.append(dict(target=what, measured=measured, goal=target, unit=unit, met=met,
                        missed_by_factor=None if met or fac is None else fac, detail=detail))

    e2e = res.get("e2e", {}).get("runs", [])
    for trial in res.get("per_frame", {}):
        d = [r for r in e2e if r["backend"] == "auto" and r["trial"] == trial]
        if d:
            add(f"end to end, quadratic, default path (auto, activation2), {trial}", d[0]["fps"],
                TARGETS["e2e_fps_quadratic"], "frames/s", True,
                f"{d[0]['frames']} frames, backend used {d[0]['backends_used']}"
                + (f"; median of {len(d[0]['passes_s'])} passes in one process" if len(d[0].get("passes_s", [])) > 1
                   else "")
                + (f"; the median of {len(d[0]['fps_processes'])} such processes ("
                   + ", ".join(f"{x:,.0f}" for x in d[0]["fps_processes"]) + " frames/s)"
                   if len(d[0].get("fps_processes", [])) > 1 else ""))
    q = [r for r in e2e if r["criterion"] in QUADRATIC and r["backend"] != "auto"]
    if q:
        b = max(q, key=lambda r: r["fps"])
        add("end to end, quadratic, fastest backend", b["fps"], TARGETS["e2e_fps_quadratic"], "frames/s", True,
            f"{b['backend']}/{b['criterion']} on {b['trial']} ({b['frames']} frames"
            f"{'' if b['full_trial'] else ', first frames only'})")
    for crit in ("minmax", "activation3"):
        c = [r for r in e2e if r["criterion"] == crit]
        if c:
            b = max(c, key=lambda r: r["fps"])
            add(f"end to end, {crit}, fastest backend", b["fps"], TARGETS[f"e2e_fps_{crit}"], "frames/s", True,
                f"{b['backend']} on {b['trial']} ({b['frames']} frames"
                f"{'' if b['full_trial'] else ', first frames only'})")
    pf = res.get("per_frame", {})
    for trial, e in pf.items():
        qs = {k: v for k, v in e["combos"].items()
              if k.split("/")[1] in QUADRATIC and "error" not in v and v["solve"]["median_ms"]}
        if qs:
            k, v = min(qs.items(), key=lambda kv: kv[1]["solve"]["median_ms"])
            add(f"solve alone, quadratic, fastest, {trial}", v["solve"]["median_ms"], TARGETS["solve_ms_quadratic"],
                "ms", False, f"{k}, {v['frames']} frames, fallbacks {v['fallback_frames']}")
        db = (res.get("default_backend") or {}).get("activation2") or "clarabel"
        # solve_motion takes the batched fast path where there is one for its backend
        dkey = f"{db}-batch/activation2" if f"{db}-batch/activation2" in e["combos"] else f"{db}/activation2"
        c = e["combos"].get(dkey)
        if c and "error" not in c:
            add(f"solve alone, default path ({dkey}), {trial}", c["solve"]["median_ms"],
                TARGETS["solve_ms_quadratic"], "ms", False,
                f"{c['frames']} frames; the backend's own time {_f(c.get('backend_own', {}).get('median_ms'))} ms")
    os_ = res.get("opensim", {})
    for trial, o in (os_.get("trials") or {}).items():
        d = [r for r in e2e if r["backend"] == "auto" and r["trial"] == trial]
        if d and o.get("time_per_frame_steady_s"):
            ours = d[0]["seconds"] / d[0]["frames"]
            add(f"faster than OpenSim SO per frame (ours: default path end to end), {trial}",
                o["time_per_frame_steady_s"] / ours, TARGETS["opensim_speedup"], "x", True,
                f"OpenSim {o['time_per_frame_steady_s'] * 1e3:.1f} ms/frame (steady, {o['frames']} frames, "
                f"AC constraint disabled) vs ours {ours * 1e3:.2f} ms/frame; different models")
        q = [r for r in e2e if r["trial"] == trial and r["criterion"] == "activation2"]
        if q and o.get("time_per_frame_steady_s"):
            b = max(q, key=lambda r: r["fps"])
            add(f"faster than OpenSim SO per frame (ours: fastest activation2 end to end), {trial}",
                o["time_per_frame_steady_s"] * b["fps"], TARGETS["opensim_speedup"], "x", True,
                f"{b['backend']}: {1e3 / b['fps']:.2f} ms/frame on {b['frames']} frames"
                f"{'' if b['full_trial'] else ' (first frames)'}")
    for c in res.get("e2e", {}).get("cli", []):
        o = (os_.get("trials") or {}).get(c["trial"]) or {}
        if o.get("time_per_frame_steady_s") and c.get("wall_s"):
            add(f"faster than OpenSim SO per frame, the whole `musclefit solve` process, {c['trial']}",
                o["time_per_frame_steady_s"] * c["frames"] / c["wall_s"], TARGETS["opensim_speedup_process"], "x",
                True, f"{c['wall_s']:.2f} s for {c['frames']} frames (start-up, imports, model load, read, solve, "
                f"write{'; median of %d processes' % len(c['walls_s']) if len(c.get('walls_s', [])) > 1 else ''}"
                f"{'; bytecode ' + res['e2e']['cli_bytecode'] if res['e2e'].get('cli_bytecode') else ''}) "
                f"vs OpenSim {o['time_per_frame_steady_s'] * 1e3:.1f} ms/frame steady")
    inf = res.get("e2e", {}).get("cli_infeasible")
    if inf and inf.get("solve_fps"):
        add(f"half-infeasible motion ({inf['trial']}, barrientos2005 + passive), solve step", inf["solve_fps"],
            TARGETS["e2e_fps_infeasible"], "frames/s", True,
            f"{inf['infeasible']} of {inf['frames']} frames infeasible, each diagnosed; "
            + (f"median of {len(inf['solve_s_runs'])} processes (solve steps "
               + ", ".join(f"{inf['frames'] / x:.0f}" for x in inf['solve_s_runs']) + " frames/s); "
               if len(inf.get("solve_s_runs", [])) > 1 else "")
            + f"whole process {inf['fps']:.0f} frames/s ({inf['wall_s']:.2f} s); geometry "
            f"{'compiled' if inf.get('compiled_geometry') else 'interpreted'}")
    for key, what in (("all", "CasADi functions only"), ("all_compiled", "with the compiled geometry library")):
        b = res.get("build", {}).get(key)
        if b:
            add(f"model build, cached (load_model, {what})", b["cached_median_s"], TARGETS["cached_build_s"], "s",
                False, f"cold {b['cold_median_s']:.2f} s; fresh process with imports "
                f"{b['process_cached_median_s']:.2f} s")
    for r in res.get("scaling", {}).get("api", []):
        if r["length"] >= 100000:
            add(f"{r['length']} frames, peak memory (solve_motion + to_csv, motion in memory)", r["maxrss_mb"],
                TARGETS["memory_100k_mb"], "MB", False, f"backend auto, used {r['backends_used']}, "
                f"{r['fps']:.0f} frames/s, {r['wall_s']:.0f} s")
    for r in res.get("scaling", {}).get("runs", []):
        if r["length"] >= 100000:
            add(f"{r['length']} frames, peak memory (streamed, chunks of {r['chunk']})", r["maxrss_mb"],
                TARGETS["memory_100k_mb"], "MB", False, f"{r['backend']}, {r['fps']:.0f} frames/s, "
                f"{r['wall_s']:.0f} s")
    return out


def render(res: dict) -> str:
    res = _ok_sections(res)
    m = res["machine"]
    L = []
    L.append(f"# musclefit benchmarks ({res['mode']} run)\n")
    L.append(f"Run {m['date']} on {m['cpu']} ({m['cpus_available']} CPUs available, shared with other work; "
             f"load average at start {m['load_average_at_start']}), {m['os']}, Python {m['python']}, "
             f"musclefit commit {m['git_commit']}{' (musclefit/ modified)' if m['musclefit_tree_modified'] else ''}; "
             f"BLAS/OpenMP threads {m['threads']}. Total wall time {res['total_wall_s']:.0f} s.\n")
    L.append("Packages: " + ", ".join(f"{k} {v}" for k, v in m["packages"].items() if v) + ".\n")
    dbk = res.get("default_backend") or {}
    L.append("Default path: `solve_motion(model, motion)` with `backend=\"auto\"`, which picks "
             + ", ".join(f"{v} for {k}" for k, v in dbk.items()) + ".\n" if dbk else "")
    L.append(f"Model {res['model']['name']} ({res['model']['n_elements']} elements); trials Seth 2019 ABD01 "
             "(abduction, 0 kg) and ABD21 (2 kg). Times are `time.perf_counter` medians; everything in one run, "
             "side by side. Generated by `python benchmarks/run.py`; numbers are measured, never typed in.\n")

    if res.get("errors"):
        L.append("**Sections that failed in this run:** " + "; ".join(f"{k}: {v}" for k, v in res["errors"].items())
                 + "\n")
    L.append("## Targets (issues 7 and 14)\n")
    rows = []
    for t in res.get("targets", []):
        met = "yes" if t["met"] else ("no" if t["met"] is not None else "–")
        miss = "" if t["met"] or t["missed_by_factor"] is None else f"{t['missed_by_factor']:.3g}x"
        rows.append([t["target"], f"{_f(t['measured'])} {t['unit']}", f"{_f(t['goal'])} {t['unit']}", met, miss,
                     t["detail"]])
    L.append(_table(["target", "measured", "goal", "met", "missed by", "detail"], rows) + "\n")

    b = res.get("build", {})
    if b:
        L.append("## Model build\n")
        L.append(_table(["set", "n", "compiled geometry", "cold median s", "cached median s",
                         "cached, fresh process incl. imports s", "cold runs", "cached runs"],
                        [[k, v["n_elements"], v.get("compiled", ""), _f(v["cold_median_s"]), _f(v["cached_median_s"]),
                          _f(v["process_cached_median_s"]), " ".join(_f(x) for x in v["cold_s"]),
                          " ".join(_f(x) for x in v["cached_s"])] for k, v in b.items()]) + "\n")
        L.append("Cold: `MUSCLEFIT_CACHE` an empty folder; cached: the same folder after the cold build. "
                 "`load_model` in a fresh process each time (the process memoises models). 'all_compiled': "
                 "`load_model(compiled=True)` into an empty folder (symbolic build, C code generation, the C "
                 "compiler with " + " ".join(COMPILE_FLAGS) + "), then the default `load_model()` from that folder, which loads the compiled "
                 "library. The rest of a full run uses that compiled model.\n")
        bc = b.get("all_compiled")
        if bc and not bc.get("compiled_geometry"):
            L.append(f"**In this run the compiled library was not picked up** by the cached load (cache keys "
                     f"{bc.get('cache_keys') or 'not recorded'}: the key hashes the model file and the geometry "
                     "code, so a change to either while the benchmark ran makes a new key)"
                     + (f"; the run compiled again ({res['recompiled_geometry_s']:.0f} s) before the per-frame "
                        "measurements." if res.get("recompiled_geometry_s") else
                        "; the rest of the run used the interpreted geometry.") + "\n")

    for trial, e in res.get("per_frame", {}).items():
        bt = e["batch"]
        L.append(f"## Per frame, {trial} ({e['frames']} frames)\n")
        L.append(f"Batch stages over the whole trial, per frame (median of {bt['kinematics']['repeats']}): "
                 f"kinematics {bt['kinematics']['median_ms']:.3f} ms, geometry {bt['geometry']['median_ms']:.3f} ms, "
                 f"assembly {bt['assembly_batch']['median_ms']:.3f} ms"
                 + (f" (geometry interpreted instead of compiled: {bt['interpreted']['geometry']['median_ms']:.3f} ms)"
                    if bt.get("interpreted") else "")
                 + f". Geometry compiled: {res.get('model', {}).get('compiled_geometry')}. One frame at a time (assemble on a 1-frame "
                 f"batch, the real-time case): median {_f(e['single_frame_assemble']['median_ms'])} ms, p95 "
                 f"{_f(e['single_frame_assemble']['p95_ms'])} ms.\n")
        L.append(f"Subset: {len(e['subset_runs'])} runs of consecutive frames {e['subset_runs']} "
                 f"({e['subset_frames']} frames); 'all' rows ran the whole trial ('x3': three passes, each frame's median "
                 f"over the passes). Solve = `Solver.solve` "
                 "(warm start from the previous frame, front-door checks included); backend own = the time the "
                 "backend reports for itself inside that (no problem check, no verification of the answer); "
                 "problem = `problem_of`; compile = `make_solver`. 'daqp-batch' rows: the batched fast path that "
                 "`solve_motion` takes with daqp (`musclefit.optim.solve_many` on the whole trial; every criterion: "
                 "activation3 as an SQP, minmax with its HiGHS LP stage): solve = that frame's DAQP update + solve "
                 "(and LP) plus the batched set-up divided by the frames; backend own = the frame's update + solve "
                 "alone; compile = the batched set-up of all frames; "
                 "'fallback frames' = frames it hands back to the per-frame path.\n")
        rows = []
        for key, c in e["combos"].items():
            if "error" in c:
                rows.append([key, "failed: " + c["error"][:150]] + [""] * 16)
                continue
            acc = c["accuracy"]
            v = c["violations"]
            rows.append([key, f"{c['frames']} ({c['measured_on']}{', x' + str(c['passes']) if c.get('passes', 1) > 1 else ''})",
                         _f(c["solve"]["median_ms"]),
                         _f(c["solve"]["p95_ms"]), _f(c.get("backend_own", {}).get("median_ms")),
                         _f(c["problem_of"]["median_ms"]), _f(c["build_s"]),
                         c["fallback_frames"], acc.get("failed_frames", "–"),
                         _f(acc.get("objective_rel_diff_median")), _f(acc.get("objective_rel_diff_max")),
                         _f(acc.get("max_force_diff_N")), _f(acc.get("max_gh_diff_N")),
                         _f(v["max_res_force_N"]), _f(v["max_res_moment_Nm"]), _f(v["max_bound_violation_N"]),
                         _f(v["max_cone_violation_N"]), _f(v["max_stability"])])
        L.append(_table(["backend/criterion", "frames", "solve med ms", "solve p95 ms", "backend own med ms",
                         "problem med ms",
                         "compile s", "fallback frames", "failed", "obj rel diff med", "obj rel diff max",
                         "max |dF| N", "max |dGH| N", "res F N", "res M N m", "bound viol N", "cone viol N",
                         "max stability"], rows) + "\n")
        L.append("Accuracy columns compare with the Clarabel reference (gap/feasibility 1e-12; activation3 at the "
                 "backend's cubic settings) on the subset frames. Polygon backends (daqp, osqp, osqp_direct) "
                 "solve an inscribed 32-gon of the GH cone, so their optimum differs from the exact-cone reference "
                 "where the cone is active. 'fallback frames': frames the requested backend failed and another "
                 "answered (timed as such). Violations: of the exact cone, in N; stability <= 1 inside.\n")
        ref = e.get("reference", {})
        if ref:
            L.append("Reference: " + "; ".join(f"{k}: {v['failed']} failed of {v['frames']}, res F "
                                               f"{_f(v['max_res_force_N'])} N, cone viol "
                                               f"{_f(v['max_cone_violation_N'])} N" for k, v in ref.items()) + ".\n")

    bl = res.get("baselines", {})
    if bl:
        L.append("## Baselines on the same frames (activation2, exact cone)\n")
        rows = []
        for trial, e in bl.items():
            ours = res["per_frame"][trial]["combos"]
            for name, v in e.items():
                acc = v["accuracy"]
                rows.append([trial, name, v["frames"], _f(v["solve"]["median_ms"]), _f(v["solve"]["p95_ms"]),
                             acc.get("failed_frames"), _f(acc.get("objective_rel_diff_max")),
                             _f(acc.get("max_force_diff_N")), _f(v["violations"]["max_res_force_N"]),
                             _f(v["violations"]["max_cone_violation_N"])])
            for key in ("clarabel/activation2", "daqp/activation2"):
                if key in ours and "error" not in ours[key]:  # the default path is one of these
                    c = ours[key]
                    rows.append([trial, f"musclefit {key}", f"{c['frames']} ({c['measured_on']})",
                                 _f(c["solve"]["median_ms"]), _f(c["solve"]["p95_ms"]),
                                 c["accuracy"].get("failed_frames"), _f(c["accuracy"].get("objective_rel_diff_max")),
                                 _f(c["accuracy"].get("max_force_diff_N")), _f(c["violations"]["max_res_force_N"]),
                                 _f(c["violations"]["max_cone_violation_N"])])
        L.append(_table(["trial", "solver", "frames", "ms/frame med", "p95", "failed", "obj rel diff max",
                         "max |dF| N", "res F N", "cone viol N"], rows) + "\n")
        L.append("cvxpy rebuild: a new `cvxpy.Problem` per frame, solved by Clarabel at 1e-10 (problem building "
                 "and canonicalisation included). SLSQP: `scipy.optimize.minimize(method='SLSQP')`, analytic "
                 "gradients, warm start from the previous frame, ftol 1e-10; slow, so timed on a small subset "
                 "(see frames). Ours: the solve step alone (problem assembly is in the per-frame table).\n")

    e2e = res.get("e2e", {})
    if e2e:
        L.append("## End to end: motion file to results file\n")
        rows = []
        for r in e2e["runs"]:
            rows.append([r["backend"], r["criterion"], r["trial"],
                         f"{r['frames']}{'' if r['full_trial'] else ' (first)'}", _f(r["fps"], "{:.0f}"),
                         _f(r["seconds"] / r["frames"] * 1e3), _f(r["read_s"]), _f(r["solve_s"]), _f(r["write_s"]),
                         _f(r["warmup_s"]), ", ".join(r["backends_used"] or []),
                         " ".join(f"{k} {v}" for k, v in r["status"].items()), _f(r["process_maxrss_mb"], "{:.0f}")])
        L.append(_table(["backend", "criterion", "trial", "frames", "frames/s", "ms/frame", "read s", "solve s",
                         "write s", "warm-up s", "backends used", "status", "process peak RSS MB"], rows) + "\n")
        L.append("`read_motion` -> `solve_motion` -> `Results.to_csv` in a fresh process per backend (the model "
                 "loaded from the cache first and not counted; a 2-frame warm-up solve first, its time shown). "
                 "'(first)': the first frames of the trial only (the combination is too slow for the whole trial "
                 "in the time budget). The auto rows are the default path, one process per trial, so their peak "
                 "RSS is that trial's memory.\n")
        if e2e.get("cli"):
            L.append(_table(["command line", "trial", "frames", "process wall s", "frames/s incl. start-up", "exit"],
                            [[f"`{c['command']}`", c["trial"], c["frames"], _f(c["wall_s"]), _f(c["fps"], "{:.0f}"),
                              c["exit_status"]] for c in e2e["cli"]]) + "\n")
            L.append("The whole `musclefit solve` process: Python start, imports, model load from the cache, "
                     "solve, write; the median of the processes run (`walls_s` in latest.json).\n")

    os_ = res.get("opensim", {})
    L.append("## OpenSim 4.6 StaticOptimization (different model)\n")
    if not os_.get("available"):
        L.append(os_.get("note", "not run") + "\n")
    else:
        rows = []
        for trial, o in os_["trials"].items():
            d = [r for r in e2e.get("runs", []) if r["backend"] == "auto" and r["trial"] == trial]
            ours = d[0]["seconds"] / d[0]["frames"] * 1e3 if d else None
            g = o["gh"]
            rows.append([trial, o["model"], o["n_muscles"], o["frames"], o["failed_frames"],
                         _f(o["time_per_frame_steady_s"] * 1e3), _f(o["time_per_frame_s"] * 1e3),
                         _f(ours), _f(o["time_per_frame_steady_s"] * 1e3 / ours if ours else None),
                         _f(g["opensim_mean_N"], "{:.0f}"), _f(g["musclefit_mean_N"], "{:.0f}"),
                         _f(g["opensim_max_N"], "{:.0f}"), _f(g["musclefit_max_N"], "{:.0f}"),
                         _f(g["rms_diff_N"], "{:.0f}"), _f(g["correlation"], "{:.2f}"),
                         _f(o.get("max_time_misalignment_s"))])
        L.append(_table(["trial", "OpenSim model", "muscles", "frames", "failed", "OpenSim ms/frame steady",
                         "OpenSim ms/frame incl. start", "ours ms/frame e2e", "ratio", "GH mean N OpenSim",
                         "GH mean N ours", "GH max N OpenSim", "GH max N ours", "GH RMS diff N", "GH corr",
                         "frame time misalignment s"],
                        rows) + "\n")
        L.append("OpenSim: Seth et al. 2019 thoracoscapular model (33 muscles) with its own IK file of the same "
                 "trial, AnalyzeTool + StaticOptimization (activation^2, muscle physiology) and a JointReaction "
                 "pass, in a subprocess. **The AC PointConstraint is disabled**: with it enforced OpenSim's SO fails "
                 "at most frames. Steady = median of OpenSim's own per-frame log times after the first; 'incl. "
                 "start' = SO wall time / frames. Ours: musclefit's default path (DAS4, `backend=\"auto\"` = "
                 f"{(res.get('default_backend') or {}).get('activation2')}, GH limit as that backend takes it), end "
                 "to end; the GH forces compared are those of that backend on the same frames. "
                 "The two models differ (muscles, joints, girdle), so the GH forces are compared, not expected "
                 "equal. The JointReaction GH force is the scapula's on the humerus, as ours.\n")

    sc = res.get("scaling", {})
    bpf = (res.get("per_frame", {}).get("ABD01") or {}).get("assembled_bytes_per_frame") or float("nan")
    if sc:
        L.append("## Scaling with motion length (streamed)\n")
        rows = []
        for r in sc["runs"]:
            s = r["split_s"]
            rows.append([r["length"], r["chunk"], _f(r["wall_s"]), _f(r["fps"], "{:.0f}"),
                         _f(s["kinematics"] / r["length"] * 1e3), _f(s["geometry"] / r["length"] * 1e3),
                         _f(s["assembly"] / r["length"] * 1e3), _f(s["solve"] / r["length"] * 1e3),
                         _f(s["write"] / r["length"] * 1e3), _f(r["rss_after_load_mb"], "{:.0f}"),
                         _f(r["maxrss_mb"], "{:.0f}"), _f(r["results_bytes"] / 1e6, "{:.1f}"),
                         " ".join(f"{k} {v}" for k, v in r["status"].items())])
        L.append(_table(["frames", "chunk", "wall s", "frames/s", "kin ms/f", "geom ms/f", "assembly ms/f",
                         "solve ms/f", "write ms/f", "RSS after model load MB", "peak RSS MB", "results file MB",
                         "status"], rows) + "\n")
        L.append(f"The recorded ABD01 trial repeated end to end (time continued) to the length, processed in chunks "
                 f"of {sc['chunk']} frames by our own loop over the public functions (Motion chunk -> "
                 f"`frames_from_motion` -> `statics.assemble` -> `problem_of` + `Solver.solve`, warm start across "
                 f"chunks -> CSV rows appended), because `solve_motion` returns its whole results table in memory. "
                 f"For scale: the assembled arrays of one frame take {bpf / 1e3:.1f} kB ({bpf * 1e5 / 1e9:.2f} GB "
                 f"for 100,000 frames assembled at once; measured on ABD01). This loop solves frame by frame "
                 f"through `Solver.solve`, not through the batched fast path. Backend "
                 f"{sc['backend']} (the default path's backend for {sc['criterion']}); one fresh process per "
                 f"length.\n")
        if sc.get("api"):
            L.append(_table(["solve_motion on frames", "wall s", "frames/s", "solve s", "to_csv s", "backends used",
                             "RSS with the motion MB", "peak RSS MB", "results file MB", "status"],
                            [[r["length"], _f(r["wall_s"]), _f(r["fps"], "{:.0f}"), _f(r["solve_s"]), _f(r["write_s"]),
                              ", ".join(r["backends_used"] or []), _f(r["rss_with_motion_mb"], "{:.0f}"),
                              _f(r["maxrss_mb"], "{:.0f}"), _f(r["results_bytes"] / 1e6, "{:.1f}"),
                              " ".join(f"{k} {v}" for k, v in r["status"].items())] for r in sc["api"]]) + "\n")
            L.append("The public API on the same long motion, held in memory: `solve_motion(model, motion)` "
                     "(defaults) then `Results.to_csv`, in a fresh process.\n")

    el = res.get("elements", {})
    if el:
        L.append("## Scaling with the element set (ABD01)\n")
        rows = []
        for k, v in el.items():
            bt = v["batch"]
            rows.append([k, v["n_elements"], _f(bt["geometry"]["median_ms"]), _f(bt["assembly_batch"]["median_ms"])]
                        + [_f(v["solves"][b]["solve"]["median_ms"]) for b in ("clarabel", "daqp")]
                        + [v["solves"]["daqp"]["frames"]])
        L.append(_table(["elements", "n", "geometry ms/frame", "assembly ms/frame", "clarabel solve med ms",
                         "daqp solve med ms", "frames"], rows) + "\n")

    pr = res.get("profile")
    if pr:
        L.append("## Where the time goes (cProfile of the default path)\n")
        L.append(f"`solve_motion(model, motion)` with the defaults on the first {pr['frames']} frames of ABD01 "
                 f"(backend used {pr['backend_used']}): {pr['wall_s']:.2f} s under the profiler "
                 f"({pr['wall_s'] / pr['frames'] * 1e3:.2f} ms/frame; the profiler adds overhead to Python-heavy "
                 "code).\n")
        L.append("Top functions by own time:\n")
        L.append(_table(["function", "file:line", "calls", "own s", "share", "own ms/frame"],
                        [[r["function"], f"{r['file']}:{r['line']}", r["ncalls"], _f(r["tottime_s"]),
                          f"{r['tottime_frac']:.1%}", _f(r["ms_per_frame_tot"])] for r in pr["top_tottime"]]) + "\n")
        L.append("musclefit functions by cumulative time:\n")
        L.append(_table(["function", "file:line", "calls", "cum s", "cum ms/frame"],
                        [[r["function"], f"{r['file']}:{r['line']}", r["ncalls"], _f(r["cumtime_s"]),
                          _f(r["ms_per_frame_cum"])] for r in pr["top_cumtime_musclefit"]]) + "\n")
    notes = list(res.get("notes") or []) + derived_notes(res)
    if notes:
        L.append("## Notes\n")
        L += [f"- {n}" for n in notes]
        L.append("")
    return "\n".join(L) + "\n"


def derived_notes(res: dict) -> list[str]:
    """Notes computed from the numbers of this run: where the time goes, what misses, fallbacks."""
    res = _ok_sections(res)
    out = []
    pf = res.get("per_frame", {})
    e2e = res.get("e2e", {}).get("runs", [])
    for trial, e in pf.items():
        b = e["batch"]
        stages = dict(kinematics=b["kinematics"]["median_ms"], geometry=b["geometry"]["median_ms"],
                      assembly=b["assembly_batch"]["median_ms"])
        db = (res.get("default_backend") or {}).get("activation2") or "clarabel"
        for key in dict.fromkeys((f"{db}-batch/activation2", f"{db}/activation2", "clarabel/activation2",
                                  "daqp/activation2")):
            c = e["combos"].get(key)
            if not c or "error" in c or c["solve"]["median_ms"] is None:
                continue
            st = dict(stages, problem_of=c["problem_of"]["median_ms"], solve=c["solve"]["median_ms"])
            tot = sum(st.values())
            parts = ", ".join(f"{k} {v:.3f} ms ({v / tot:.0%})" for k, v in st.items())
            own = c.get("backend_own", {}).get("median_ms")
            rest = ("the batched set-up (standard form, QR reduction, polygon rows, verification; all frames at "
                    "once, divided by the frames)" if "-batch" in key else
                    "the front door (problem check, standard form, verification of the answer)")
            extra = (f"; of the solve, the backend itself takes {own:.3f} ms and {rest} the other "
                     f"{c['solve']['median_ms'] - own:.3f} ms" if own is not None else "")
            bk = key.split("/")[0].replace("-batch", "")
            d = [r for r in e2e if r["trial"] == trial and r["criterion"] == "activation2" and r["full_trial"]
                 and (r.get("backends_used") or []) == [bk]]
            e2e_txt = ""
            if d:
                d.sort(key=lambda r: r["backend"] != "auto")  # the default path first
                ms = d[0]["seconds"] / d[0]["frames"] * 1e3
                e2e_txt = (f" End to end (backend={d[0]['backend']}, which used {bk}) it is {ms:.3f} ms/frame; "
                           f"the difference, {ms - tot:+.3f} ms/frame, is building the results table, the "
                           f"humerus angles and writing the CSV (writing alone "
                           f"{d[0]['write_s'] / d[0]['frames'] * 1e3:.3f} ms/frame), and the solver compile and "
                           f"cold first frame, less any difference in machine load between the two measurements.")
            out.append(f"{trial}, {key}: stages per frame (medians) {parts}; sum {tot:.3f} ms, i.e. at most "
                       f"{1e3 / tot:.0f} frames/s before writing results{extra}.{e2e_txt}")
        g = stages["geometry"]
        if g > 0:
            comp = res.get("model", {}).get("compiled_geometry")
            out.append(f"{trial}: the geometry stage alone ({g:.3f} ms/frame, "
                       f"{'compiled' if comp else 'interpreted'} CasADi geometry) allows at most {1e3 / g:.0f} "
                       f"frames/s; for the 5,000 frames/s target (0.2 ms a frame for everything) it would have to "
                       f"fit in about half of that budget, i.e. get about {g / 0.1:.1f}x faster"
                       + (" (it already does)." if g <= 0.1 else "."))
        for key, c in e["combos"].items():
            if "error" in c:
                out.append(f"{trial}, {key}: failed to run: {c['error'][:300]}")
                continue
            if c["fallback_frames"]:
                out.append(f"{trial}, {key}: {c['fallback_frames']} of {c['frames']} frames fell back to "
                           f"{', '.join(k for k in c['backends_used'] if k != key.split('/')[0])} "
                           f"(first note: {c['fallback_notes'][0] if c['fallback_notes'] else 'none'}); its "
                           f"times are those of the fallback for those frames.")
            acc = c["accuracy"]
            if acc.get("failed_frames"):
                out.append(f"{trial}, {key}: {acc['failed_frames']} frames failed (not solved).")
            if (acc.get("max_force_diff_N") or 0) > 1.0:
                out.append(f"{trial}, {key}: largest muscle-force difference to the reference "
                           f"{acc['max_force_diff_N']:.3g} N (objective relative difference up to "
                           f"{acc.get('objective_rel_diff_max', float('nan')):.2g}).")
    pr = res.get("profile")
    if pr and pr.get("top_tottime"):
        top = ", ".join(f"{r['function']} ({r['file']}) {r['tottime_frac']:.0%}" for r in pr["top_tottime"][:5])
        out.append(f"Profile of the default path, top own time: {top}.")
    return out
