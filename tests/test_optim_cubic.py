"""The cubed criterion (activation3) on DAQP: the SQP of ``daqp_.cubic_sqp``.

Checked against two independent solvers of the same problem (Clarabel's interior point on
cvxpy's cone form, IPOPT on the smooth NLP) on real frames, against a closed form, and on
its failure path (no convergence: the frame is handed back and another backend answers).
"""
from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest

from musclefit import kinematics, statics
from musclefit.motion import read_motion
from musclefit.optim import ProblemBatch, solve, solve_many
from musclefit.optim._testproblems import closed_activation3, one_joint

REPO = Path(__file__).resolve().parents[1]
daqp_ = importlib.import_module("musclefit.optim.backends.daqp_")


@pytest.fixture(scope="module")
def flx(model):
    """Every 25th frame of FLX21 (2 kg flexion), consecutive so the warm start is used."""
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX21.csv")[::25]
    fr, _ = kinematics.frames_from_motion(model, mo)
    return statics.assemble(model, fr)


def test_closed_form_two_muscles():
    r, s_, M = (0.02, 0.035, 0.05), (100.0, 250.0, 60.0), 3.0
    sol = solve(one_joint(r, s_, M), "activation3", "daqp", fallback=None)
    assert sol.status == "optimal" and sol.backend == "daqp"
    np.testing.assert_allclose(sol.x[:3], closed_activation3(r, s_, M), rtol=1e-10)


@pytest.mark.parametrize("gh_cone", [False, True])
def test_batched_sqp_matches_interior_point_and_ipopt(model, flx, gh_cone):
    """Without the GH cone the problems are identical for all three; with it DAQP takes the
    inscribed 32-gon, so its optimum may only be higher, by at most the polygon's share."""
    batch = ProblemBatch.from_assembled(flx, model.pcsa * 1e-4, gh_cone=gh_cone)
    sols = list(solve_many(batch, "activation3", "daqp", fallback=None))
    assert all(s.status == "optimal" and s.extras.get("batched") for s in sols)
    assert all("SQP" in s.extras["raw_status"] for s in sols)
    steps = [int(s.extras["raw_status"].split("SQP, ")[1].split()[0]) for s in sols]
    assert max(steps[1:]) <= 12, steps      # warm-started from the frame before
    for j in range(0, len(batch), 3):
        p = batch.problem(j)
        ref = solve(p, "activation3", "clarabel", fallback=None)
        nlp = solve(p, "activation3", "ipopt", fallback=None)
        # Clarabel ends some of these frames "optimal_inaccurate" (a failure); IPOPT solves all
        assert nlp.ok
        best = min(ref.objective, nlp.objective) if ref.ok else nlp.objective
        if gh_cone:
            assert sols[j].objective >= best * (1 - 1e-6)
            assert sols[j].objective <= best * (1 + 2e-2)
        else:
            # at least as low as both (they stop at 1e-8..1e-10), and not far below
            assert sols[j].objective <= best * (1 + 1e-9), (j, sols[j].objective, best)
            assert sols[j].objective >= best * (1 - 1e-5)
            np.testing.assert_allclose(sols[j].x[:model.n_elements], nlp.x[:model.n_elements], atol=0.5)
        assert sols[j].eq_residual < 1e-8 and sols[j].bound_violation <= 1e-9


def test_per_frame_path_equals_batched(model, flx):
    batch = ProblemBatch.from_assembled(flx, model.pcsa * 1e-4, gh_cone=True)
    many = list(solve_many(batch, "activation3", "daqp", fallback=None))
    prev = None
    for j in range(len(batch)):
        s = solve(batch.problem(j), "activation3", "daqp", warm=prev, fallback=None)
        assert s.ok and not s.extras.get("batched")
        # same problem and optimum; the SQPs stop at 1e-12 of J, which leaves the flat
        # directions of the cube free to a few 1e-3 N
        assert abs(s.objective / many[j].objective - 1) < 1e-9
        np.testing.assert_allclose(s.x[:model.n_elements], many[j].x[:model.n_elements], atol=0.05)
        prev = s


def test_sqp_that_does_not_converge_is_handed_back(model, flx, monkeypatch):
    monkeypatch.setattr(daqp_, "SQP_MAXIT", 1)
    monkeypatch.setattr(daqp_, "SQP_RTOL", 0.0)
    monkeypatch.setattr(daqp_, "SQP_TOL", 0.0)
    batch = ProblemBatch.from_assembled(flx, model.pcsa * 1e-4, gh_cone=True)
    sols = list(solve_many(batch[:3], "activation3", "daqp"))
    for s in sols:
        assert s.ok and s.backend == "clarabel"
        assert "cubic SQP did not converge in 1 steps" in s.fallback_note
