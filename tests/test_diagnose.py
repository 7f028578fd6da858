"""Why a frame is infeasible: analytic problems with known answers, then the real model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from musclefit.diagnose import diagnose, summarise_diagnoses
from musclefit.optim import Problem


def _two_muscles(load, ub=3.0, passive=0.0):
    """x1 + x2 = load (one force equation), two muscles with active range ub."""
    return Problem(A_eq=np.array([[1.0, 1.0]]), b_eq=np.array([load]), lb=np.full(2, passive),
                   ub=np.full(2, passive + ub), muscle_idx=np.arange(2), scale=np.full(2, ub),
                   passive=np.full(2, passive), eq_names=("arm.force.y",))


def test_strength_factor_of_two_muscles():
    d = diagnose(_two_muscles(10.0), {"pair": (0, 1)}, gap_vector=np.array([-4.0]))
    assert d.strength_factor == pytest.approx(10.0 / 6.0, rel=1e-9)
    assert d.at_limit == {"pair": (2, 2)}
    assert d.unbalanced == (("arm.force.y", 4.0),)
    assert "needs 1.67x" in d.note() and "arm.force.y 4 N" in d.note() and "pair 2/2" in d.note()


def test_strength_factor_counts_the_passive_force():
    # passive 1 N each: 2 N are there for free, the active 6 N must cover 8 N: s = 4/3
    d = diagnose(_two_muscles(10.0, ub=3.0, passive=1.0), {"a": (0,), "b": (1,)})
    assert d.strength_factor == pytest.approx(8.0 / 6.0, rel=1e-9)


def test_no_strength_suffices_when_a_cone_forbids_the_direction():
    # x0 muscle (pulls +x only), x1, x2: a joint force that must satisfy |x2| <= x1 (a cone);
    # equations: x0 + x1 = 0 and x2 = 5 -> x1 = -x0 <= 0, but the cone needs x1 >= 5
    A = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    C = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    p = Problem(A_eq=A, b_eq=np.array([0.0, 5.0]), lb=np.array([0.0, -np.inf, -np.inf]),
                ub=np.array([1.0, np.inf, np.inf]), muscle_idx=np.array([0]), scale=np.ones(1),
                passive=np.zeros(1), cones=(C,))
    d = diagnose(p, {"m": (0,)})
    assert math.isinf(d.strength_factor) and "stability cone" in d.limiting
    assert "no muscle strength suffices" in d.note()


def test_feasible_frame_needs_no_more_than_its_strength():
    d = diagnose(_two_muscles(3.0), {"pair": (0, 1)})
    assert d.strength_factor == pytest.approx(0.5, rel=1e-9)


def test_real_infeasible_frames_are_diagnosed_and_the_factor_is_right():
    """On the real model: scaling every element's strength by the reported factor (a bit
    more) makes the frame feasible, a bit less does not."""
    import musclefit
    from musclefit.motion import read_motion
    from musclefit.optim import solve
    from musclefit.kinematics import frames_from_motion
    from musclefit.statics import assemble, problem_of

    from conftest import REPO

    model = musclefit.load_model("das4_shoulder_barrientos2005")  # seed 001's set: too weak for 2 kg
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX21.csv")[::40]
    res = musclefit.solve_motion(model, mo)
    bad = res.table.index[res.table["status"] == "infeasible"]
    assert len(bad) > 0, "expected infeasible frames on FLX21 with seed 001's parameters"
    notes = res.table.loc[bad, "note"]
    assert notes.str.contains("needs").all() and notes.str.contains("at their limit").all()
    assert any("why" in line for line in res.metadata["diagnosis"])
    i = int(bad[0])
    s = float(notes.iloc[0].split("needs ")[1].split("x")[0])
    frames = frames_from_motion(model, mo[i:i + 1])[0]
    asm = assemble(model, frames)
    p = problem_of(asm, 0, model.pcsa * 1e-4)

    def scaled(f):
        k = p.muscle_idx
        ub = p.ub.copy()
        ub[k] = p.passive + f * p.scale
        return Problem(A_eq=p.A_eq, b_eq=p.b_eq, lb=p.lb, ub=ub, muscle_idx=k, scale=f * p.scale,
                       passive=p.passive, pcsa=p.pcsa, names=p.names, eq_names=p.eq_names, cones=p.cones)

    # the note prints two decimals; the LP used the 32-gon inside the cone, so allow a margin
    assert solve(scaled(s * 1.03), "activation2", "clarabel").status == "optimal"
    assert solve(scaled(s * 0.97), "activation2", "clarabel").status == "infeasible"


def test_summary_groups_the_frames():
    d1 = diagnose(_two_muscles(10.0), {"pair": (0, 1)}, gap_vector=np.array([-4.0]))
    d2 = diagnose(_two_muscles(7.0), {"pair": (0, 1)}, gap_vector=np.array([-1.0]))
    lines = summarise_diagnoses([d1, d2, None])
    assert lines[0] == "why 2 frames are infeasible:"
    assert "median 1.42x, largest 1.67x" in lines[1]
    assert "arm.force.y (2 frames)" in " ".join(lines) and "pair (2 frames)" in " ".join(lines)
    assert "--reserves" in lines[-1]


def test_warm_started_lp_finds_linprogs_factor_on_consecutive_frames():
    """The re-used HiGHS instance (the previous frame's basis verified on this frame, or
    HiGHS started from it) finds the same smallest strength factor as a cold
    ``scipy.optimize.linprog`` of the same LP."""
    from scipy.optimize import linprog

    import musclefit
    from musclefit.diagnose import DiagnosisLP
    from musclefit.kinematics import frames_from_motion
    from musclefit.motion import read_motion
    from musclefit.optim.problem import cone_to_polygon
    from musclefit.statics import assemble, problem_of

    from conftest import REPO

    model = musclefit.load_model("das4_shoulder_barrientos2005")
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX21.csv")[60:140:4]
    asm = assemble(model, frames_from_motion(model, mo)[0])
    lp = DiagnosisLP()
    factors = []
    for j in range(asm.A.shape[0]):
        p = problem_of(asm, j, model.pcsa * 1e-4)
        d = diagnose(p, {}, lp=lp)
        n, k = p.n, p.muscle_idx
        M = np.zeros((k.size, n + 1))
        M[np.arange(k.size), k] = 1.0
        M[:, n] = -p.scale
        G, h = cone_to_polygon(p.cones[0], 32, inscribed=True)
        ub = p.ub.copy()
        ub[k] = np.inf
        r = linprog(np.eye(n + 1)[n], A_ub=np.vstack([M, np.hstack([G, np.zeros((G.shape[0], 1))])]),
                    b_ub=np.concatenate([p.passive, h]), A_eq=np.hstack([p.A_eq, np.zeros((p.m, 1))]), b_eq=p.b_eq,
                    bounds=[(a if np.isfinite(a) else None, b if np.isfinite(b) else None)
                            for a, b in zip(np.append(p.lb, 0.0), np.append(ub, np.inf))], method="highs")
        assert r.status == 0
        assert d.strength_factor == pytest.approx(r.x[n], rel=1e-7, abs=1e-9)
        factors.append(d.strength_factor)
    assert max(factors) > 1.0 > min(factors)   # both feasible and infeasible frames were in the run
    # both ways were taken: the previous basis verified on this frame, and HiGHS from it
    assert 0 < lp.reused < len(factors), lp.reused


def _chain(b1, b2):
    """x1 + x2 = b1, x2 + x3 = b2, three muscles of active range 1: for (3, 1) the least
    strength is s = 2 with x1 at its limit (x3 = 0); for (1, 3) the mirror, x3 at its limit."""
    return Problem(A_eq=np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]]), b_eq=np.array([b1, b2]), lb=np.zeros(3),
                   ub=np.ones(3), muscle_idx=np.arange(3), scale=np.ones(3), passive=np.zeros(3),
                   eq_names=("e1", "e2"))


def test_a_previous_basis_is_used_only_where_it_is_still_optimal():
    """The strength LP re-uses the last frame's basis only after verifying it on this
    frame: a basis of (3, 1) is not optimal for (1, 3) (HiGHS solves that frame), the
    basis of (1, 3) is for the next frame, (1.1, 3): s = 3 - 1.1 there."""
    from musclefit.diagnose import DiagnosisLP

    lp = DiagnosisLP()
    groups = {"m1": (0,), "m2": (1,), "m3": (2,)}
    d1 = diagnose(_chain(3.0, 1.0), groups, lp=lp)
    assert lp.reused == 0 and d1.strength_factor == pytest.approx(2.0) and set(d1.at_limit) == {"m1"}
    d2 = diagnose(_chain(1.0, 3.0), groups, lp=lp)
    assert lp.reused == 0 and d2.strength_factor == pytest.approx(2.0) and set(d2.at_limit) == {"m3"}
    d3 = diagnose(_chain(1.1, 3.0), groups, lp=lp)
    assert lp.reused == 1 and d3.strength_factor == pytest.approx(1.9) and set(d3.at_limit) == {"m3"}
