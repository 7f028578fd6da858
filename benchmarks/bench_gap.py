"""An infeasible frame's extra steps side by side: its infeasibility claim, its gap, its diagnosis.

Usage::

    python benchmarks/bench_gap.py [--trial ABD01] [--rounds 3] [--out DIR]

The frames: a trial (default ABD01) with seed 001's parameters and the passive model
(``das4_shoulder_barrientos2005``, ``passive=True``), the motion of ``benchmarks/run.py``'s
half-infeasible target; the infeasible ones are those DAQP's batched solve calls infeasible,
as ``solve_motion`` hands them to the gap. On those frames, in frame order, each way over
all of them in turn (the order swapped every round):

- the gap: :class:`musclefit.optim.gap.GapSolver` (certified bounded least squares,
  warm-started from the previous frame's bound pattern) against Clarabel's SOCP
  (:func:`~musclefit.optim.gap.gap_clarabel`, what the front door used before), with the
  agreement of the two (residual norms, components, the equation of the largest residual);
- the diagnosis: :func:`musclefit.diagnose.diagnose` with one re-used :class:`DiagnosisLP`
  (the previous basis verified first) against the same with HiGHS on every frame (its warm
  start from the previous basis, as before), with whether their notes are identical;
- the infeasibility claim: DAQP's batched solve of the whole trial, a frame after an
  infeasible one first tried against that frame's Farkas multiplier, against DAQP on
  every frame (``farkas=False``): the infeasible frames' own times, with whether every
  status and the solved frames' forces are the same.

Per-frame medians and means over the frames, the median of ``--rounds`` rounds. Writes
``<out>/gap_latest.json`` and ``.md`` (default ``benchmarks/results``); numbers are measured,
never typed in.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
from _bench_common import machine_info, now_utc  # noqa: E402


def infeasible_problems(trial: str):
    import musclefit
    from musclefit.kinematics import frames_from_motion
    from musclefit.optim import ProblemBatch
    from musclefit.optim.backends import daqp_
    from musclefit.optim.criteria import get_criterion
    from musclefit.pipeline import _group_index
    from musclefit.statics import assemble

    model = musclefit.load_model("das4_shoulder_barrientos2005")
    motion = musclefit.read_motion(REPO / "datasets" / "motion" / "seth2019" / f"{trial}.csv")
    frames = frames_from_motion(model, motion)[0]
    asm = assemble(model, frames, passive=True, conoid=True)
    batch = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4)
    raw = daqp_.solve_many(batch, get_criterion("activation2"), None, None)
    idx = np.flatnonzero(np.asarray(raw.status) == "infeasible")
    return ([batch.problem(int(j)) for j in idx], motion.n_frames, _group_index(model), model.evaluator.compiled,
            batch)


def claims(batch, farkas: bool):
    """DAQP's batched solve of the whole trial with or without the Farkas proof: (statuses,
    the infeasible frames' own times, the frames proven, the forces, the wall time)."""
    from musclefit.optim.backends import daqp_
    from musclefit.optim.criteria import get_criterion

    t0 = time.perf_counter()
    raw = daqp_.solve_many(batch, get_criterion("activation2"), None if farkas else {"farkas": False}, None)
    wall = time.perf_counter() - t0
    st = np.asarray(raw.status)
    proven = int(sum("Farkas" in str(w) for w in raw.raw_status))
    return st, np.asarray(raw.solve_time)[st == "infeasible"], proven, raw.x, wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trial", default="ABD01")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results"))
    a = ap.parse_args(argv)
    from musclefit.diagnose import DiagnosisLP, diagnose
    from musclefit.optim.gap import GapSolver, gap_clarabel

    t_start = time.perf_counter()
    probs, n_frames, groups, compiled, batch = infeasible_problems(a.trial)
    print(f"[gap] {a.trial}: {len(probs)} infeasible of {n_frames} frames", flush=True)
    rounds = []
    agree = None
    clock = time.perf_counter
    for rnd in range(a.rounds):
        gs = GapSolver()

        def timed(fn):
            """fn(p)[0] of every frame, and its time."""
            out, ts = [], []
            for p in probs:
                t0 = clock()
                out.append(fn(p)[0])
                ts.append(clock() - t0)
            return out, ts

        # each way over all the frames in turn (the order swapped every round), so that
        # neither runs in the other's wake
        if rnd % 2 == 0:
            (g_new, t_new), (g_cla, t_cla) = timed(gs), timed(gap_clarabel)
        else:
            (g_cla, t_cla), (g_new, t_new) = timed(gap_clarabel), timed(gs)
        lp_new, lp_old = DiagnosisLP(), DiagnosisLP()

        def run_diag(lp, verify):
            out, ts = [], []
            for p, g in zip(probs, g_new):
                if not verify:
                    lp._status = None            # HiGHS on every frame (from the previous basis)
                t0 = clock()
                out.append(diagnose(p, groups, g, lp=lp))
                ts.append(clock() - t0)
            return out, ts

        if rnd % 2 == 0:
            (d_new, t_dnew), (d_old, t_dold) = run_diag(lp_new, True), run_diag(lp_old, False)
        else:
            (d_old, t_dold), (d_new, t_dnew) = run_diag(lp_old, False), run_diag(lp_new, True)
        # the infeasibility claims: DAQP on every frame, or a frame after an infeasible one
        # first tried against that frame's Farkas multiplier
        if rnd % 2 == 0:
            c_new, c_old = claims(batch, True), claims(batch, False)
        else:
            c_old, c_new = claims(batch, False), claims(batch, True)
        ok = c_new[0] == "optimal"
        nrm = [(np.linalg.norm(g) - np.linalg.norm(c)) / np.linalg.norm(c) for g, c in zip(g_new, g_cla)]
        comp = [float(np.abs(g - c).max() / np.abs(c).max()) for g, c in zip(g_new, g_cla)]
        argmax_same = sum(int(np.argmax(np.abs(g)) == np.argmax(np.abs(c))) for g, c in zip(g_new, g_cla))
        same_notes = sum(int(x.note() == y.note()) for x, y in zip(d_new, d_old))
        med, mean = (lambda v: 1e3 * float(np.median(v))), (lambda v: 1e3 * float(np.mean(v)))
        rounds.append(dict(gap_new_med=med(t_new), gap_new_mean=mean(t_new), gap_clarabel_med=med(t_cla),
                           gap_clarabel_mean=mean(t_cla), diag_new_med=med(t_dnew), diag_new_mean=mean(t_dnew),
                           diag_highs_med=med(t_dold), diag_highs_mean=mean(t_dold),
                           claim_new_med=med(c_new[1]), claim_new_mean=mean(c_new[1]), claim_daqp_med=med(c_old[1]),
                           claim_daqp_mean=mean(c_old[1]), batch_new_s=c_new[4], batch_daqp_s=c_old[4]))
        agree = dict(counts=gs.counts, basis_reused=lp_new.reused, same_notes=same_notes,
                     norm_rel_diff_min=float(min(nrm)), norm_rel_diff_max=float(max(nrm)),
                     component_rel_diff_max=float(max(comp)), argmax_same=argmax_same,
                     claims_proven=c_new[2], claims_infeasible=int((c_new[0] == "infeasible").sum()),
                     claims_same_status=bool((c_new[0] == c_old[0]).all()),
                     claims_force_diff_max=float(np.abs(c_new[3][ok] - c_old[3][ok]).max(initial=0.0)))
        print(f"[gap] round {rnd + 1}/{a.rounds}: {rounds[-1]}", flush=True)
    summary = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
    res = dict(generated=now_utc(), machine=machine_info(), trial=a.trial, frames=n_frames, infeasible=len(probs),
               compiled_geometry=compiled, rounds=rounds, summary=summary, agreement=agree,
               wall_s=time.perf_counter() - t_start)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "gap_latest.json").write_text(json.dumps(res, indent=1))
    text = render(res)
    (out / "gap_latest.md").write_text(text)
    print(text, end="")
    return 0


def render(res: dict) -> str:
    s, ag, info = res["summary"], res["agreement"], res["machine"]
    counts = ", ".join(f"{v} {k}" for k, v in ag["counts"].items() if v)
    L = [f"# An infeasible frame's claim, gap and diagnosis, side by side ({res['trial']}, seed 001's parameters + "
         "passive)",
         "",
         f"Run {res['generated']} on {info.get('cpu', '?')} ({info.get('cpus_available', '?')} CPUs, shared), Python "
         f"{info.get('python', '?')}. {res['infeasible']} of {res['frames']} frames infeasible (DAQP's batched "
         f"solve), each way over all of them in turn, in frame order (the order swapped every round); per-frame medians and means over the frames, the "
         f"median of {len(res['rounds'])} rounds. Total wall time {res['wall_s']:.0f} s. Generated by "
         f"`python benchmarks/bench_gap.py`; numbers are measured, never typed in.", "",
         "| step | this version: median / mean ms | before: median / mean ms | ratio of means |",
         "| --- | --- | --- | --- |",
         f"| least-squares gap: certified BVLS (before: Clarabel's SOCP) | {s['gap_new_med']:.3f} / "
         f"{s['gap_new_mean']:.3f} | {s['gap_clarabel_med']:.3f} / {s['gap_clarabel_mean']:.3f} | "
         f"{s['gap_clarabel_mean'] / s['gap_new_mean']:.1f}x |",
         f"| diagnosis: previous basis verified first (before: HiGHS every frame) | {s['diag_new_med']:.3f} / "
         f"{s['diag_new_mean']:.3f} | {s['diag_highs_med']:.3f} / {s['diag_highs_mean']:.3f} | "
         f"{s['diag_highs_mean'] / s['diag_new_mean']:.2f}x |",
         f"| infeasibility claim: a Farkas multiplier of an earlier frame tried first (before: DAQP every frame) | "
         f"{s['claim_new_med']:.3f} / {s['claim_new_mean']:.3f} | {s['claim_daqp_med']:.3f} / "
         f"{s['claim_daqp_mean']:.3f} | {s['claim_daqp_mean'] / s['claim_new_mean']:.1f}x |", "",
         f"The claims over the whole trial (DAQP's batched solve, {res['frames']} frames): {s['batch_new_s']:.3f} s "
         f"against {s['batch_daqp_s']:.3f} s; {ag['claims_proven']} of its {ag['claims_infeasible']} infeasible frames "
         f"proven by a multiplier; {'the same status on every frame' if ag['claims_same_status'] else 'STATUSES DIFFER'}"
         f", the solved frames' forces {'identical' if ag['claims_force_diff_max'] == 0 else 'within %.1e N' % ag['claims_force_diff_max']}.", "",
         f"Agreement (last round): the gap answered by {counts}; its residual norm minus Clarabel's, relative: "
         f"{ag['norm_rel_diff_min']:.2e} to {ag['norm_rel_diff_max']:.2e} (negative: lower than Clarabel's); largest "
         f"component difference {ag['component_rel_diff_max']:.2e} of the largest residual; the same equation of "
         f"the largest residual on {ag['argmax_same']} of {res['infeasible']} frames. Diagnosis: the previous basis "
         f"verified on {ag['basis_reused']} frames; the same note on {ag['same_notes']} of {res['infeasible']}."]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
