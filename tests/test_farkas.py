"""Infeasibility proven by a Farkas multiplier (musclefit.optim.backends.daqp_): small
problems with known answers, the proof against HiGHS's verdict on random boxes, then the
batched path on real infeasible frames, with the proof and without it."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from musclefit.optim.backends.daqp_ import farkas_bound, farkas_multiplier, farkas_proves

INF = np.inf


def test_one_variable_that_cannot_reach_its_equation():
    """z in [0, 1], z = 2: the multiplier -1 gives the bound ||r||^2 = 1 (z* = 1, r = -1)."""
    R, rl, ru, lo, hi = np.array([[1.0]]), np.array([2.0]), np.array([2.0]), np.array([0.0]), np.array([1.0])
    lam = farkas_multiplier(R, rl, ru, lo, hi)
    np.testing.assert_allclose(lam, [-1.0], rtol=1e-5)
    L, sc, c1 = farkas_bound(lam, R, rl, ru, lo, hi)
    assert L == pytest.approx(1.0) and c1 == pytest.approx(1.0)
    assert not farkas_proves(np.array([1.0]), R, rl, ru, lo, hi, 0.0)   # the wrong sign proves nothing


def test_a_feasible_frame_is_never_proven_infeasible():
    """z in [0, 1], z = 0.5: no multiplier can prove it (every one is tried on a grid)."""
    R, rl, ru, lo, hi = np.array([[1.0]]), np.array([0.5]), np.array([0.5]), np.array([0.0]), np.array([1.0])
    lam = farkas_multiplier(R, rl, ru, lo, hi)
    assert lam is None
    for v in np.linspace(-5, 5, 41):
        assert farkas_bound(np.array([v]), R, rl, ru, lo, hi)[0] <= 1e-15


def test_a_one_sided_row_and_an_infinite_bound():
    """z1 + z2 = 3 with z in [0, 1]^2 is infeasible; z1 - z2 <= 0.5 (one-sided) does not
    help; a multiplier leaning on the row's infinite lower side proves nothing."""
    R = np.array([[1.0, 1.0], [1.0, -1.0]])
    rl, ru = np.array([3.0, -INF]), np.array([3.0, 0.5])
    lo, hi = np.zeros(2), np.ones(2)
    lam = farkas_multiplier(R, rl, ru, lo, hi)
    # z* = (1, 1), r = (-1, 0): the bound is ||r||^2 = 1 (to the QP's regularisation)
    np.testing.assert_allclose(lam, [-1.0, 0.0], rtol=1e-5, atol=1e-9)
    assert farkas_bound(lam, R, rl, ru, lo, hi)[0] == pytest.approx(1.0, rel=1e-5)
    assert farkas_bound(np.array([-1.0, -1.0]), R, rl, ru, lo, hi)[0] == -INF
    # the same rows with the equation at 1.5 are feasible: no proof
    assert farkas_multiplier(R, np.array([1.5, -INF]), np.array([1.5, 0.5]), lo, hi) is None


def _highs_feasible(R, rl, ru, lo, hi):
    import highspy

    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    nr, k = R.shape
    inf = highspy.kHighsInf
    h.addVars(k, lo, hi)
    for i in range(nr):
        h.addRow(max(rl[i], -inf), min(ru[i], inf), k, np.arange(k, dtype=np.int32), R[i])
    h.run()
    return h.getModelStatus().name


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), nr=st.integers(1, 6), k=st.integers(1, 8), shift=st.floats(0.0, 5.0))
def test_a_proof_is_never_wrong_and_a_clear_infeasibility_is_found(seed, nr, k, shift):
    """Random rows (equalities, one- and two-sided) over a box: whenever a multiplier (from
    the least squares, or drawn at random) proves the rows infeasible, HiGHS finds them
    infeasible; when HiGHS does, the least squares' multiplier proves it unless the rows
    miss the box by a hair (their least-squares gap, by an independent BVLS, below 1e-2)."""
    from musclefit.optim.gap import bvls

    rng = np.random.default_rng(seed)
    R = rng.normal(size=(nr, k))
    lo = rng.uniform(-1.0, 0.0, k)
    hi = lo + rng.uniform(0.0, 2.0, k)
    centre = R @ rng.uniform(lo, hi) + shift * rng.normal(size=nr)
    kind = rng.integers(0, 3, nr)                       # 0 equality, 1 upper only, 2 both sides
    rl = np.where(kind == 0, centre, np.where(kind == 1, -INF, centre - 0.1))
    ru = np.where(kind == 0, centre, centre + np.where(kind == 1, -0.2, 0.1))
    verdict = _highs_feasible(R, rl, ru, lo, hi)
    lam = farkas_multiplier(R, rl, ru, lo, hi)
    if lam is not None:
        assert verdict == "kInfeasible"
    for _ in range(5):
        if farkas_proves(rng.normal(size=nr) * 3.0, R, rl, ru, lo, hi, 0.0):
            assert verdict == "kInfeasible"
    if verdict == "kInfeasible":
        _, r, *_ = bvls(np.hstack([R, -np.eye(nr)]), np.zeros(nr), np.concatenate([lo, rl]),
                        np.concatenate([hi, ru]))
        if np.linalg.norm(r) > 1e-2:
            assert lam is not None
    else:
        assert verdict == "kOptimal" and lam is None


@pytest.fixture(scope="module")
def weak_batch():
    """FLX21 with seed 001's muscles (too weak for 2 kg) and the passive model: a chunk in
    which most frames are infeasible."""
    import musclefit
    from musclefit.kinematics import frames_from_motion
    from musclefit.motion import read_motion
    from musclefit.optim import ProblemBatch
    from musclefit.statics import assemble

    from conftest import REPO

    model = musclefit.load_model("das4_shoulder_barrientos2005")
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX21.csv")[0:400:2]
    asm = assemble(model, frames_from_motion(model, mo)[0], passive=True)
    return ProblemBatch.from_assembled(asm, model.pcsa * 1e-4)


@pytest.mark.parametrize("criterion", ["activation2", "minmax", "activation3"])
def test_the_proof_changes_no_frame_of_a_real_trial(weak_batch, criterion):
    """With the proof and without it, the batched path gives every frame the same status
    and the solved frames the same forces; most infeasible frames are proven, not solved."""
    from musclefit.optim.backends import daqp_
    from musclefit.optim.criteria import get_criterion

    crit = get_criterion(criterion)
    on = daqp_.solve_many(weak_batch, crit)
    off = daqp_.solve_many(weak_batch, crit, {"farkas": False})
    assert list(on.status) == list(off.status)
    inf = on.status == "infeasible"
    proven = np.array(["Farkas" in s for s in on.raw_status])
    assert inf.sum() >= 40 and proven.sum() >= 0.8 * inf.sum(), (inf.sum(), proven.sum())
    assert not proven[~inf].any() and not any("Farkas" in s for s in off.raw_status)
    ok = on.status == "optimal"
    assert ok.sum() >= 20
    np.testing.assert_array_equal(on.x[ok], off.x[ok])
    # every frame proven infeasible has a positive least-squares gap (as the front door confirms)
    from musclefit.optim.gap import GapSolver

    gs = GapSolver()
    for j in np.flatnonzero(proven)[::10]:
        g, _, _ = gs(weak_batch.problem(j))
        assert np.abs(g).max() > 1e-3
