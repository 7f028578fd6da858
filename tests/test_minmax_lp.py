"""Min-max's stage-1 LP (:class:`musclefit.optim.backends.daqp_.MinmaxLP`): the previous
frame's optimal basis, verified on the new frame, stands in for HiGHS only when it is
optimal there; on a toy LP with a known optimum, then on consecutive real frames of DAS4
against HiGHS itself."""
from __future__ import annotations

import numpy as np
import pytest

from musclefit import kinematics, statics
from musclefit.motion import read_motion
from musclefit.optim import ProblemBatch, solve_many
from musclefit.optim.backends import daqp_

from conftest import REPO

INF = np.inf


def _toy(e, chi=(1.0, 1.0, 1.0)):
    """min t s.t. e_i z_i <= t, z_1 + z_2 + z_3 = 1, 0 <= z <= chi: t* = 1 / sum(1 / e_i)
    when no upper bound binds."""
    rows = np.ones((1, 3))
    return dict(rows=rows, lo=np.ones(1), hi=np.ones(1), e=np.asarray(e, float), f=np.zeros(3),
                clo=np.zeros(3), chi=np.asarray(chi, float))


def test_a_basis_still_optimal_gives_the_new_optimum_without_highs(monkeypatch):
    lp = daqp_.MinmaxLP()
    st, t, _, basis = lp.solve(**_toy([1.0, 2.0, 4.0]))
    assert st == "optimal" and t == pytest.approx(4 / 7, rel=1e-12) and lp.reused == 0
    runs = []
    monkeypatch.setattr(lp.highs, "run", lambda: runs.append(1) or (_ for _ in ()).throw(AssertionError("ran")))
    st, t, word, b2 = lp.solve(**_toy([1.0, 2.0, 4.01]), basis=basis)
    assert st == "optimal" and t == pytest.approx(1 / (1 + 0.5 + 1 / 4.01), rel=1e-12)
    assert lp.reused == 1 and not runs and b2 is basis and "verified" in word


def test_a_basis_no_longer_optimal_goes_to_highs():
    lp = daqp_.MinmaxLP()
    _, _, _, basis = lp.solve(**_toy([1.0, 2.0, 4.0]))
    # z_1 <= 0.1 binds: the old basis (z_1 basic at 4/7) is infeasible; t* = 0.9 / (1/2 + 1/4)
    st, t, _, _ = lp.solve(**_toy([1.0, 2.0, 4.0], chi=(0.1, 1.0, 1.0)), basis=basis)
    assert st == "optimal" and t == pytest.approx(1.2, rel=1e-10) and lp.reused == 0
    # a basis from elsewhere (not this instance's last optimum) is not trusted without HiGHS
    other = daqp_.MinmaxLP()
    _, _, _, foreign = other.solve(**_toy([1.0, 2.0, 4.0]))
    lp2 = daqp_.MinmaxLP()
    st, t, _, _ = lp2.solve(**_toy([1.0, 2.0, 4.01]), basis=foreign)
    assert st == "optimal" and lp2.reused == 0


def test_a_basis_that_breaks_a_row_goes_to_highs():
    """The old vertex keeps z_3 at its upper bound; with e_3 a hundred times larger its row
    e_3 z_3 <= t is broken there, so HiGHS finds the new vertex."""
    lp = daqp_.MinmaxLP()
    # z_3 <= 0.05 binds at e = (1, 1, 1): z_3 = 0.05 at its upper bound, t* = 0.475
    _, t0, _, basis = lp.solve(**_toy([1.0, 1.0, 1.0], chi=(1.0, 1.0, 0.05)))
    assert t0 == pytest.approx(0.475, rel=1e-10)
    # e_3 = 100: keeping z_3 at its upper bound would give e_3 z_3 = 5 > t; the optimum is
    # z_1 = z_2 = t, z_3 = t / 100
    st, t, _, _ = lp.solve(**_toy([1.0, 1.0, 100.0], chi=(1.0, 1.0, 0.05)), basis=basis)
    assert st == "optimal" and t == pytest.approx(1 / (1 + 1 + 0.01), rel=1e-10) and lp.reused == 0


@pytest.fixture(scope="module")
def consecutive(model):
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv")[300:360]
    fr, _ = kinematics.frames_from_motion(model, mo)
    return ProblemBatch.from_assembled(statics.assemble(model, fr), model.pcsa * 1e-4)


def test_consecutive_real_frames_give_highs_t_star(model, consecutive, monkeypatch):
    """Batched min-max on 60 consecutive ABD01 frames with the verified basis, and with HiGHS
    on every frame: the same t* (1e-9) and forces (1e-6 N); the shortcut answered frames."""
    made = []
    real = daqp_.MinmaxLP

    class Recording(real):
        def __init__(self):
            super().__init__()
            made.append(self)

    monkeypatch.setattr(daqp_, "MinmaxLP", Recording)
    fast = list(solve_many(consecutive, "minmax", "daqp"))
    assert made and sum(lp.reused for lp in made) > 0
    monkeypatch.setattr(Recording, "_verified", lambda self, *a: None)
    slow = list(solve_many(consecutive, "minmax", "daqp"))
    assert sum(lp.reused for lp in made[1:]) == 0
    for a, b in zip(fast, slow):
        assert a.status == b.status == "optimal"
        assert a.extras["t_star"] == pytest.approx(b.extras["t_star"], rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-6)


def _highs(c, A, rlo, rhi, lo, hi, basis=None):
    import highspy

    h = daqp_._quiet_highs(highspy)
    h.setOptionValue("presolve", "off")
    m, n = A.shape
    nz = A != 0.0
    h.passModel(n, m, int(nz.sum()), 2, 1, 0.0, c, lo, hi, rlo, rhi,
                np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int32),
                np.nonzero(nz)[1].astype(np.int32), A[nz], np.zeros(n, dtype=np.int32))
    if basis is not None:
        h.setBasis(basis)
    h.run()
    return h


def test_highs_statuses_match_highs_own():
    """The statuses read from HiGHS's basic variables and its solution are HiGHS's own (a
    nonbasic equality row may be named at either bound: it sits at both)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        m, n = 6, 9
        A = rng.standard_normal((m, n))
        x0 = rng.uniform(0.2, 0.8, n)
        r0 = A @ x0
        rlo = np.where(rng.random(m) < 0.5, -INF, r0 - 0.5)
        rhi = r0 + 0.5
        rlo[0] = rhi[0] = r0[0]
        lo, hi = np.zeros(n), np.ones(n)
        hi[1] = lo[1] = 0.3                       # a fixed column
        h = _highs(rng.standard_normal(n), A, rlo, rhi, lo, hi)
        cs, rs = daqp_.highs_statuses(h, lo, hi, rlo, rhi)
        b = h.getBasis()
        hc = np.array([int(s) for s in b.col_status])
        hr = np.array([int(s) for s in b.row_status])
        fixed_c = lo == hi
        assert np.array_equal(cs[~fixed_c], hc[~fixed_c])
        assert np.array_equal(cs[fixed_c] == daqp_._B_BASIC, hc[fixed_c] == daqp_._B_BASIC)
        eqr = rlo == rhi
        assert np.array_equal(rs[~eqr], hr[~eqr])
        assert np.array_equal(rs[eqr] == daqp_._B_BASIC, hr[eqr] == daqp_._B_BASIC)


def test_highs_statuses_on_real_frames_are_highs_own(consecutive, monkeypatch):
    """On 60 consecutive ABD01 frames (min-max, HiGHS on every frame): after each HiGHS
    optimum the statuses read from its basic variables are those of its basis (equality
    rows: basic or not, as HiGHS says)."""
    real = daqp_.highs_statuses
    seen = []

    def checked(h, lo, hi, rlo, rhi, sol=None):
        cs, rs = real(h, lo, hi, rlo, rhi, sol)
        b = h.getBasis()
        hc = np.array([int(s) for s in b.col_status])
        hr = np.array([int(s) for s in b.row_status])
        eqr = rlo == rhi
        assert np.array_equal(cs, hc)
        assert np.array_equal(rs[~eqr], hr[~eqr]) and np.array_equal(rs[eqr] == 1, hr[eqr] == 1)
        seen.append(eqr.sum())
        return cs, rs

    monkeypatch.setattr(daqp_, "highs_statuses", checked)
    monkeypatch.setattr(daqp_.MinmaxLP, "_verified", lambda self, *a: None)
    assert all(s.status == "optimal" for s in solve_many(consecutive, "minmax", "daqp"))
    assert len(seen) == 60 and min(seen) > 0


def test_highs_statuses_read_highs_basis_where_a_value_is_off_its_bounds():
    """A nonbasic value at neither of its finite bounds (as a scaled solve could leave it):
    the statuses are then HiGHS's own, read from its basis."""
    import highspy

    S = highspy.HighsBasisStatus

    class Fake:
        def getBasicVariables(self):
            return None, np.array([1, -1])          # column 1 and row 0 basic

        def getSolution(self):
            class Sol:
                col_value = [0.5 + 1e-12, 0.3]      # column 0: nonbasic, not exactly at 0.5
                row_value = [1.0, 2.0]
            return Sol()

        def getBasis(self):
            class B:
                col_status = [S.kLower, S.kBasic]
                row_status = [S.kBasic, S.kUpper]
            return B()

    lo, hi = np.array([0.5, 0.0]), np.array([1.0, 1.0])
    rlo, rhi = np.array([-INF, -INF]), np.array([3.0, 2.0])
    cs, rs = daqp_.highs_statuses(Fake(), lo, hi, rlo, rhi)
    assert list(cs) == [0, 1] and list(rs) == [1, 2]
    # exactly at its bound: read from the values, the same statuses
    Fake.getSolution = lambda self: type("Sol", (), {"col_value": [0.5, 0.3], "row_value": [1.0, 2.0]})()
    Fake.getBasis = lambda self: (_ for _ in ()).throw(AssertionError("the basis was read"))
    cs, rs = daqp_.highs_statuses(Fake(), lo, hi, rlo, rhi)
    assert list(cs) == [0, 1] and list(rs) == [1, 2]
