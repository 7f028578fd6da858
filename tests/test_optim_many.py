"""The multi-frame front door ``solve_many``: the batched DAQP path against per-frame solves
on the DAS4 shoulder, ProblemBatch frames equal to statics.problem_of, a toy backend with
its own ``solve_many`` and a toy criterion, both registered here; one ``verify`` and one
``choose_backend``."""
from __future__ import annotations

import importlib
import types

import numpy as np
import pytest

from musclefit import kinematics, statics
from musclefit.errors import BackendError, ProblemError
from musclefit.motion import read_motion
from musclefit.optim import (Criterion, ProblemBatch, backends, choose_backend, criteria, register_backend,
                             register_criterion, solve, solve_many, verify)
from musclefit.optim._testproblems import one_joint
from musclefit.optim.backends import BackendInfo, RawBatch, RawResult

from conftest import REPO

backends_mod = importlib.import_module("musclefit.optim.backends")   # the module, not backends()


@pytest.fixture(scope="module")
def abd(model):
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "ABD21.csv")[::40]
    fr, _ = kinematics.frames_from_motion(model, mo)
    return fr, statics.assemble(model, fr)


# --------------------------------------------------------------------------- ProblemBatch
@pytest.mark.parametrize("gh_cone", [True, False])
def test_problem_batch_frames_equal_problem_of(model, abd, gh_cone):
    _, asm = abd
    pcsa = model.pcsa * 1e-4
    w = {f"force.{e}": 2.0 for e in model.element_names[:4]}
    batch = ProblemBatch.from_assembled(asm, pcsa, gh_cone=gh_cone, weights=w).check()
    assert len(batch) == asm.A.shape[0]
    for j in (0, len(batch) - 1):
        p, q = batch.problem(j), statics.problem_of(asm, j, pcsa, gh_cone=gh_cone, weights=w)
        for f in p.__dataclass_fields__:
            a, b = getattr(p, f), getattr(q, f)
            if f == "cones":
                assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
            elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                assert np.array_equal(a, b), f
            else:
                assert a == b, f
        assert p.structure_key() == q.structure_key()
    sub = batch[1:3]
    assert len(sub) == 2 and np.array_equal(sub.problem(0).A_eq, batch.problem(1).A_eq)


def test_problem_batch_check_names_the_frame(model, abd):
    _, asm = abd
    b = asm.b.copy()
    b[2, 5] = np.nan
    batch = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4)
    bad = ProblemBatch(**{**{f: getattr(batch, f) for f in batch.__dataclass_fields__}, "b": b})
    with pytest.raises(ProblemError, match=r"ProblemBatch frame 2: Problem.b_eq has a non-finite value"):
        solve_many(bad)
    with pytest.raises(ProblemError, match=r"ProblemBatch.scale has shape"):
        ProblemBatch(**{**{f: getattr(batch, f) for f in batch.__dataclass_fields__},
                        "scale": batch.scale[:, :3]}).check()


# --------------------------------------------------------------------------- batched DAQP
@pytest.mark.parametrize("criterion", ["activation2", "stress2", "force2"])
def test_solve_many_daqp_equals_per_frame_solve(model, abd, criterion):
    fr, asm = abd
    pcsa = model.pcsa * 1e-4
    batch = ProblemBatch.from_assembled(asm, pcsa)
    sols = list(solve_many(batch, criterion, "daqp"))
    assert len(sols) == fr.n
    n_batched = 0
    prev = None
    for j, s in enumerate(sols):
        ref = solve(statics.problem_of(asm, j, pcsa), criterion, "daqp", warm=prev)
        assert s.status == ref.status and s.backend == ref.backend == "daqp"
        if ref.x is None:
            continue
        prev = ref
        n_batched += bool(s.extras.get("batched"))
        # the batched and the per-frame reductions agree to round-off (measured < 1e-9 N)
        assert np.max(np.abs(s.x - ref.x)) < 1e-8
        assert s.objective == pytest.approx(ref.objective, rel=1e-9)
        np.testing.assert_allclose(s.activations, ref.activations, atol=1e-9)
        assert s.eq_residual <= 1e-6 * (1 + np.abs(asm.b[j]).max()) and s.cone_violation <= 1e-6
    assert n_batched >= fr.n // 2
    assert sols[0].build_time > 0 and all(s.build_time == 0 for s in sols[1:] if s.extras.get("batched"))


def test_the_batched_records_are_what_their_dataclasses_make(model, abd):
    """The batched path's ``Solution`` and the pipeline's ``FrameResult`` are made without
    their frozen ``__init__`` (:func:`musclefit.optim.solve.frozen_record`): each has
    exactly its class's fields, equals what ``__init__`` makes of them, and stays frozen."""
    import dataclasses

    from musclefit.optim.solve import Solution
    from musclefit.pipeline import FrameResult, iter_solve

    fr, asm = abd
    sols = [s for s in solve_many(ProblemBatch.from_assembled(asm, model.pcsa * 1e-4), "activation2", "daqp")
            if s.extras.get("batched")]
    results = [r for _, r in iter_solve(model, fr)]
    assert sols and len(results) == fr.n
    heavy = statics.frames_from_coordinates(model, np.tile(model.reference_coordinates(), (2, 1)),
                                            hand_load=[0.0, 30.0])   # the second frame infeasible
    results += [r for _, r in iter_solve(model, heavy)]
    assert [r.status for r in results[-2:]] == ["optimal", "infeasible"] and results[-1].tensions is None
    for obj, cls in [*((s, Solution) for s in sols), *((r, FrameResult) for r in results)]:
        assert type(obj) is cls
        assert list(vars(obj)) == [f.name for f in dataclasses.fields(cls)]
        made = cls(**vars(obj))
        assert repr(made) == repr(obj)
        with pytest.raises(dataclasses.FrozenInstanceError):
            obj.status = "changed"
        assert dataclasses.replace(obj, status="x").status == "x" and obj.status != "x"


def test_solve_many_equals_the_deprecated_solve_batch(model, abd):
    """The old entry point goes through the same backend call: bit-identical answers."""
    from musclefit.optim.batch import solve_batch
    _, asm = abd
    lay = asm.layout
    pcsa = model.pcsa * 1e-4
    br = solve_batch(asm.A, asm.b, asm.lb, asm.ub, np.arange(lay.n_muscles), asm.scale, asm.passive,
                     cone=asm.cone, gh_idx=np.arange(lay.gh.start, lay.gh.stop), pcsa=pcsa)
    sols = list(solve_many(ProblemBatch.from_assembled(asm, pcsa), "activation2", "daqp"))
    for j, s in enumerate(sols):
        assert bool(s.extras.get("batched")) == br.ok[j]
        if br.ok[j]:
            assert np.max(np.abs(s.x - br.x[j])) <= 1e-9
            assert s.objective == pytest.approx(br.objective[j], rel=1e-12)


def test_infeasible_frames_are_handed_back_and_confirmed(model):
    q = np.tile(model.reference_coordinates(), (4, 1))
    fr = statics.frames_from_coordinates(model, q, hand_load=[0.0, 30.0, 0.0, 30.0])
    asm = statics.assemble(model, fr)
    batch = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4)
    sols = list(solve_many(batch, "activation2", "daqp"))
    assert [s.status for s in sols] == ["optimal", "infeasible", "optimal", "infeasible"]
    assert [bool(s.extras.get("batched")) for s in sols] == [True, False, True, False]
    for s in sols[1::2]:
        assert s.x is None and s.gap > 1.0
        assert s.fallback_note.startswith("batched fast path: daqp exitflag -1") and \
            s.fallback_note.endswith("; confirmed per frame")   # its claim confirmed, not solved again
        assert s.extras["batch_note"].startswith("daqp exitflag")
    # with reserves the handed-back frames come back with reserve actuators
    rs = list(solve_many(batch, "activation2", "daqp", reserves=True))
    assert [s.status for s in rs] == ["optimal", "optimal_with_reserves"] * 2
    np.testing.assert_allclose(rs[0].x, sols[0].x, atol=0)


@pytest.mark.parametrize("criterion,backend", [("minmax", "clarabel"), ("activation2", "clarabel")])
def test_solve_many_per_frame_backends_match_solve(model, abd, criterion, backend):
    """Kinds and backends without a batched path: every frame through the per-frame Solver,
    warm-started from the previous frame, as solve() gives it."""
    _, asm = abd
    pcsa = model.pcsa * 1e-4
    batch = ProblemBatch.from_assembled(asm, pcsa)[:3]
    sols = list(solve_many(batch, criterion, backend))
    prev = None
    for j, s in enumerate(sols):
        ref = solve(batch.problem(j), criterion, backend, warm=prev)
        prev = ref if ref.x is not None else prev
        assert s.status == ref.status and not s.extras.get("batched") and "batch_note" not in s.extras
        np.testing.assert_allclose(s.x, ref.x, atol=1e-9)


def test_solve_many_errors_are_raised_by_the_call(model, abd):
    _, asm = abd
    batch = ProblemBatch.from_assembled(asm, None)
    with pytest.raises(ProblemError, match="criterion 'stress2' needs Problem.pcsa"):
        solve_many(batch, "stress2")
    with pytest.raises(BackendError, match="cannot take criterion 'activation3'"):
        solve_many(batch, "activation3", "osqp_direct")
    with pytest.raises(ProblemError, match="takes a ProblemBatch"):
        solve_many(batch.problem(0))


# --------------------------------------------------------------------------- a toy backend
R, S = np.array([0.02, 0.04]), np.array([100.0, 200.0])


def _kkt(c, d, A, b):
    """min sum (c y - d)^2 s.t. A y = b (every variable in the criterion), by its KKT system."""
    n, m = c.shape[-1], b.shape[-1]
    K = np.zeros(c.shape[:-1] + (n + m, n + m))
    i = np.arange(n)
    K[..., i, i] = 2.0 * c * c
    K[..., :n, n:] = np.swapaxes(A, -1, -2)
    K[..., n:, :n] = A
    rhs = np.concatenate([2.0 * c * d, b], axis=-1)
    return np.linalg.solve(K, rhs[..., None])[..., :n, 0]


def _toy_module(calls):
    mod = types.ModuleType("toy_kkt")

    class Compiled:
        def solve(self, std, warm=None):
            calls["per_frame"] += 1
            calls["warm"].append(warm)
            y = _kkt(std.c, std.d, std.A, std.b)   # bounds ignored: the front door must notice
            return RawResult("optimal", y, 1, 0.0, "kkt")

    def build(std, criterion, options=None):
        if std.z_idx.size or std.obj_idx.size != std.N:
            raise ValueError("toy KKT backend: every variable must be in the criterion")
        return Compiled()

    def solve_many(batch, crit, options=None, warm=None):
        calls["many"] += 1
        c, d = crit.coefficients_of(batch.scale, batch.passive, batch.pcsa, batch.weight_vector())
        x = _kkt(c, d, batch.A, batch.b)
        N = len(batch)
        return RawBatch(np.full(N, "optimal", dtype=object), x, np.ones(N, int), np.zeros(N),
                        np.full(N, "kkt", dtype=object), 0.0, None)

    mod.build, mod.solve_many = build, solve_many
    return mod


@pytest.fixture
def toy_backend():
    calls = dict(many=0, per_frame=0, warm=[])
    info = BackendInfo("toykkt", "toy_kkt", (), frozenset({"QP"}), "exact", "nothing to install (a test)")
    register_backend(info, _toy_module(calls))
    try:
        yield calls
    finally:
        backends_mod.REGISTRY.pop("toykkt", None)
        backends_mod._MODULES.pop("toykkt", None)


def test_toy_backend_with_solve_many(toy_backend):
    """Moments 1..9.5 N m on two muscles (F <= S): up to 8.5 N m the equality-constrained
    optimum F = M r S^2 / sum(r^2 S^2) is inside the bounds; above it muscle 2 would exceed
    200 N. Those frames fail the verification, go per frame, the toy fails again and the
    auto fallback (Clarabel) gives F2 = 200, F1 = (M - 0.04 * 200) / 0.02."""
    Ms = np.array([1.0, 4.0, 9.0, 6.0, 9.5])
    ps = [one_joint(R, S, M) for M in Ms]
    batch = ProblemBatch(A=np.stack([p.A_eq for p in ps]), b=np.stack([p.b_eq for p in ps]),
                         lb=np.stack([p.lb for p in ps]), ub=np.stack([p.ub for p in ps]),
                         muscle_idx=ps[0].muscle_idx, scale=np.stack([p.scale for p in ps]),
                         passive=np.stack([p.passive for p in ps]), names=ps[0].names)
    assert "activation2" in {b["name"]: b for b in backends()}["toykkt"]["criteria"]
    sols = list(solve_many(batch, "activation2", "toykkt"))
    assert toy_backend["many"] == 1 and toy_backend["per_frame"] == 2
    for M, s in zip(Ms, sols):
        assert s.status == "optimal"
        if M <= 8.5:
            assert s.backend == "toykkt" and s.extras["batched"] and s.fallback_note == ""
            np.testing.assert_allclose(s.x, M * R * S ** 2 / np.sum(R ** 2 * S ** 2), rtol=1e-12)
        else:
            assert s.backend == "clarabel"
            assert s.extras["batch_note"].startswith("toykkt answer failed the verification (bound violation")
            assert "toykkt failed (kkt (claimed optimal, but bound violation" in s.fallback_note
            np.testing.assert_allclose(s.x, [(M - 0.04 * 200) / 0.02, 200.0], rtol=1e-7)
    # the per-frame solves are warm-started from the previous frame that had forces
    assert toy_backend["warm"][0] is sols[1] and toy_backend["warm"][1] is sols[3]


# --------------------------------------------------------------------------- a toy criterion
def _volume_criterion(F0, L0):
    """sum (x / F0)^2 * L0: a weighted quadratic, c = sqrt(w L0) / F0, d = 0."""
    def coefficients(scale, passive, pcsa, w):
        c = np.sqrt(w * L0) / F0
        return c, np.zeros_like(c)
    return Criterion("volume2", "QP", 2, "sum of (x/F0)^2 * optimal fibre length (a test)", coefficients)


@pytest.fixture
def register(monkeypatch):
    def reg(crit):
        monkeypatch.setitem(criteria, crit.name, crit)   # undone after the test
        monkeypatch.delitem(criteria, crit.name)
        return register_criterion(crit)
    return reg


@pytest.mark.parametrize("backend", ["daqp", "clarabel"])
def test_toy_criterion_closed_form(register, backend):
    """min sum L0_i (F_i / F0_i)^2 s.t. r . F = M (plus reactions that do not change the
    muscles): F_i = M (r_i / w_i) / sum(r_j^2 / w_j) with w = L0 / F0^2."""
    F0, L0 = np.array([300.0, 500.0]), np.array([0.10, 0.06])
    crit = register(_volume_criterion(F0, L0))
    assert "volume2" in {b["name"]: b for b in backends()}[backend]["criteria"]
    assert choose_backend("volume2") == "daqp"
    Ms = np.array([0.5, 1.0, 2.0])
    ps = [one_joint(R, S, M, reaction=True, contact=True) for M in Ms]
    batch = ProblemBatch(A=np.stack([p.A_eq for p in ps]), b=np.stack([p.b_eq for p in ps]),
                         lb=np.stack([p.lb for p in ps]), ub=np.stack([p.ub for p in ps]),
                         muscle_idx=ps[0].muscle_idx, scale=np.stack([p.scale for p in ps]),
                         passive=np.stack([p.passive for p in ps]))
    sols = list(solve_many(batch, "volume2", backend, fallback=None))
    w = L0 / F0 ** 2
    for M, s in zip(Ms, sols):
        assert s.status == "optimal" and s.backend == backend and s.criterion == "volume2"
        assert bool(s.extras.get("batched")) == (backend == "daqp")
        F = M * (R / w) / np.sum(R ** 2 / w)
        np.testing.assert_allclose(s.x[:2], F, rtol=1e-7)
        assert s.objective == pytest.approx(np.sum(w * F ** 2), rel=1e-7)
        assert crit.objective(s.x[:2], ps[0].scale, ps[0].passive) == pytest.approx(s.objective, rel=1e-12)


def test_toy_criterion_on_the_shoulder_equals_weighted_force2(model, abd, register):
    """The same criterion written as force2 with weights L0 / F0^2 (another code path)."""
    _, asm = abd
    F0, L0 = model.F0, model.LoM
    register(_volume_criterion(F0, L0))
    batch = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4)[:4]
    sols = list(solve_many(batch, "volume2", "daqp"))
    wb = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4, weights=L0 / F0 ** 2)[:4]
    refs = list(solve_many(wb, "force2", "clarabel"))
    for s, r in zip(sols, refs):
        assert s.status == r.status
        if r.x is not None:
            assert s.objective == pytest.approx(r.objective, rel=1e-6)
            np.testing.assert_allclose(s.x[:model.n_elements], r.x[:model.n_elements], atol=2e-3)


def test_criterion_as_data_is_validated():
    with pytest.raises(ProblemError, match="kind 'QP' has power 2"):
        Criterion("bad", "QP", 3, "", lambda *a: (1, 0))
    with pytest.raises(ProblemError, match="already registered"):
        register_criterion(criteria["activation2"])
    with pytest.raises(ProblemError, match="no coefficients"):
        register_criterion(Criterion("nocoef", "QP", 2, ""))


# --------------------------------------------------------------------------- verify, auto
def test_verify_vectorised_equals_single_frame(model, abd):
    _, asm = abd
    batch = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4)
    sols = list(solve_many(batch, "activation2", "daqp"))
    X = np.array([s.x if s.x is not None else np.full(batch.n, np.nan) for s in sols])
    X[0, 0] += 5.0                                   # one equation off by 5 N * moment arm
    X[1, 0] = batch.ub[1, 0] + 1.0                  # and a bound
    v = verify(batch.A, batch.b, batch.lb, batch.ub, X, cones=batch.cone, cone_idx=batch.cone_idx)
    for j in range(len(batch)):
        p = batch.problem(j)
        one = verify(p.A_eq, p.b_eq, p.lb, p.ub, X[j], cones=p.cones)
        assert bool(one.ok) == bool(v.ok[j])
        if np.isfinite(X[j]).all():
            for f in ("eq", "eq_scale", "bound", "cone", "x_scale"):
                assert float(getattr(one, f)) == pytest.approx(float(getattr(v, f)[j]), rel=1e-12, abs=1e-10)  # round-off of A x
    assert not v.ok[0] and v.failures(0)[0].startswith("equality residual")
    assert not v.ok[1] and any(f.startswith("bound violation") for f in v.failures(1))


def test_choose_backend_is_the_pipeline_rule():
    from musclefit.optim.backends import installed
    assert "daqp" in installed() and "clarabel" in installed()
    for c in ("activation2", "stress2", "force2", "minmax", "activation3"):
        assert choose_backend(c) == "daqp"
        assert choose_backend(c, exact_cones=True) == "clarabel"
    with pytest.raises(ProblemError, match="unknown criterion"):
        choose_backend("nope")


def test_choose_backend_without_daqp_and_clarabel(monkeypatch):
    reg = dict(backends_mod.REGISTRY)
    for name in ("daqp", "clarabel"):
        info = reg[name]
        monkeypatch.setitem(backends_mod.REGISTRY, name,
                            BackendInfo(**{**info.__dict__, "requires": ("surely_not_installed_pkg",)}))
    assert choose_backend("activation2") == "ipopt" and choose_backend("activation3") == "ipopt"


def test_an_infeasibility_claim_is_confirmed_not_solved_again(model, monkeypatch):
    """A frame the batched path finds infeasible goes to the gap with the backend's claim;
    the per-frame backend is not called for it (and a wrong claim is caught by the gap)."""
    from musclefit.optim.backends import RawBatch

    q = np.tile(model.reference_coordinates(), (2, 1))
    fr = statics.frames_from_coordinates(model, q, hand_load=[0.0, 30.0])
    batch = ProblemBatch.from_assembled(statics.assemble(model, fr), model.pcsa * 1e-4)
    daqp_ = importlib.import_module("musclefit.optim.backends.daqp_")
    calls = []
    real = daqp_.DaqpCompiled.solve
    monkeypatch.setattr(daqp_.DaqpCompiled, "solve", lambda self, std, warm=None: calls.append(1) or real(self, std, warm))
    sols = list(solve_many(batch, "activation2", "daqp"))
    assert [s.status for s in sols] == ["optimal", "infeasible"] and calls == []
    # a claim that is wrong (frame 0 is feasible) is refused by the gap and falls back
    real_many = daqp_.solve_many

    def lying(*a, **k):
        rb = real_many(*a, **k)
        st = rb.status.copy()
        st[0] = "infeasible"
        x = rb.x.copy()
        x[0] = np.nan
        return RawBatch(st, x, rb.iterations, rb.solve_time, rb.raw_status, rb.setup_time, rb.extras)
    monkeypatch.setattr(daqp_, "solve_many", lying)
    sols = list(solve_many(batch, "activation2", "daqp"))
    assert sols[0].status == "optimal" and sols[0].backend == "clarabel"
    assert "claimed infeasible, but least-squares gap" in sols[0].fallback_note


def test_batched_minmax_equals_the_per_frame_path(model, abd):
    """min-max batched on DAQP (stage 1 on one warm-started HiGHS in the scaled variables,
    stage 2 with the caps) finds the per-frame path's t* and forces."""
    from musclefit.optim.solve import Solver

    _, asm = abd
    batch = ProblemBatch.from_assembled(asm, model.pcsa * 1e-4)
    sols = list(solve_many(batch, "minmax", "daqp"))
    assert all(s.extras.get("batched") and s.status == "optimal" for s in sols)
    solver = Solver(batch.problem(0), "minmax", "daqp")
    prev = None
    for j, s in enumerate(sols):
        ref = solver.solve(batch.problem(j), warm=prev)
        prev = ref
        assert s.extras["t_star"] == pytest.approx(ref.extras["t_star"], rel=1e-10)
        # the largest activation is t* (1 + 1e-3) at most, as the criterion says (to rounding)
        assert np.max(s.activations) <= s.extras["t_star"] * (1 + 1e-3) * (1 + 1e-12) + 1e-9
        np.testing.assert_allclose(s.x, ref.x, atol=1e-4)
        assert s.objective == pytest.approx(ref.objective, rel=1e-7)


def test_a_batch_keeps_its_recent_problems_and_no_more():
    """``ProblemBatch.problem`` keeps what it made (the diagnosis asks for an infeasible
    frame's Problem again after its chunk is solved), but at most KEPT_PROBLEMS of them, so
    that a long batch solved per frame does not keep a Problem for every frame."""
    from musclefit.optim import problem as problem_mod

    n = problem_mod.KEPT_PROBLEMS + 40
    p = one_joint(R, S, 2.0)
    batch = ProblemBatch(A=np.repeat(p.A_eq[None], n, 0), b=np.repeat(p.b_eq[None], n, 0),
                         lb=np.repeat(p.lb[None], n, 0), ub=np.repeat(p.ub[None], n, 0),
                         muscle_idx=p.muscle_idx, scale=np.repeat(p.scale[None], n, 0),
                         passive=np.repeat(p.passive[None], n, 0), names=p.names)
    first = batch.problem(0)
    assert batch.problem(0) is first
    made = [batch.problem(j) for j in range(n)]
    assert len(batch.__dict__["_made"]) == problem_mod.KEPT_PROBLEMS
    assert batch.problem(n - 1) is made[-1]
    again = batch.problem(0)                            # made anew, equal to the first
    assert again is not first
    np.testing.assert_array_equal(again.A_eq, first.A_eq)
