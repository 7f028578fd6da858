"""From a motion to results: the solve of every frame and the results rows.

Python API::

    import musclefit
    model = musclefit.load_model()                       # das4_shoulder, 103 elements
    motion = musclefit.read_motion("datasets/motion/seth2019/ABD01.csv")
    res = musclefit.solve_motion(model, motion, criterion="activation2", backend="auto")
    res.table                                            # pandas, one row per frame
    res.to_csv("abd01.csv"); res.to_parquet("abd01.parquet"); res.to_sto("abd01.sto")
    # a long motion, streamed to its file (memory flat in the number of frames):
    path, stats, meta = musclefit.pipeline.solve_motion_to_file(model, motion, "abd01.parquet")

The stages live apart: :mod:`musclefit.kinematics` turns the motion into frames (ISB
mapping, girdle, dynamics, plausibility); :func:`iter_solve` assembles each chunk of frames
(:mod:`musclefit.statics`) and solves it through :func:`musclefit.optim.solve_many`;
:class:`RowBuilder` makes the results rows by the named columns of :class:`ResultSchema`;
:func:`run_motion` hands them to a sink chunk by chunk (a list for :func:`solve_motion`, a
:class:`musclefit.results.ResultsWriter` for :func:`solve_motion_to_file`). The command
line (:mod:`musclefit.cli`) owns Ctrl-C, SIGTERM and the exit codes.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .errors import MotionDataError, ProblemError
from .diagnose import DiagnosisLP, diagnose, summarise_diagnoses
from .results import STATUS, Results, ResultRows, check_output, read_results, summarise, write_results  # noqa: F401
from .kinematics import (GIRDLE_SOURCES, KIN_CHUNK, PLAUSIBLE, POSTURE_COLUMNS, frames_from_motion,  # noqa: F401
                         iter_kinematics, motion_kinematics)
from .statics import Assembled, Frames, assemble, make_layout


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class FrameResult:
    """The result of one frame (plain data)."""

    status: str
    objective: float
    tensions: np.ndarray | None
    activations: np.ndarray | None
    reactions: dict  # sc, ac, gh (thorax frame), gh_glenoid, st (2,), conoid
    gh_magnitude: float
    gh_stability: float
    residual_force: float
    residual_moment: float
    backend: str
    note: str
    build_time: float
    solve_time: float
    gap: float | None = None
    reserves: np.ndarray | None = None
    diagnosis: object = None  # musclefit.diagnose.Diagnosis of a frame the muscles could not carry
    passive_forces: np.ndarray | None = None  # (k,) N, each element's passive force (passive model)


def _rows(layout) -> tuple[np.ndarray, np.ndarray]:
    """The force and the moment equations of a layout's topology."""
    top = layout.topology
    return np.array(top.force_rows), np.array(top.moment_rows)


def reaction_blocks(layout) -> dict[str, tuple[str, ...]]:
    """The results blocks of the reactions: ``reaction`` (joints: ball and constraint
    kinds), ``st`` (contacts), ``conoid`` (ligaments), each the reaction names in order."""
    out = {"reaction": (), "st": (), "conoid": ()}
    for r in layout.reactions:
        key = "reaction" if r.kind in ("ball", "constraint") else "st" if r.kind == "contact" else "conoid"
        out[key] += (r.name,)
    return out


def residuals(asm: Assembled, i: int, x: np.ndarray, reserves: np.ndarray | None = None) -> tuple[float, float]:
    """Largest absolute residual of the force (N) and moment (N m) equations (with the
    reserve actuators, one per equation, when the frame needed them)."""
    r = asm.A[i] @ x - asm.b[i]
    if reserves is not None:
        r = r + reserves
    fr, mr = _rows(asm.layout)
    return float(np.max(np.abs(r[fr]))), float(np.max(np.abs(r[mr])))


#: Frames assembled and solved together: about 150 kB a frame while they are (the geometry's
#: moment arms, the equilibrium matrices, the reduced QP), so 256 frames keep a run near
#: 40 MB above its start, and measured no slower than 2048 (0.59 against 0.67 ms a frame
#: on ABD01, side by side, one thread).
CHUNK = 256


def _slice_frames(frames: Frames, sl: slice) -> Frames:
    return Frames(**{k: (v[sl] if isinstance(v, np.ndarray) else v) for k, v in frames.__dict__.items()})


def iter_solve(model, frames: Frames, criterion: str = "activation2", backend: str = "auto",
               gh_constraint: bool = True, conoid: bool = False, reserves: bool = False, weights=None,
               passive: bool = False, chunk: int | None = None):
    """Solve every frame, ``chunk`` frames at a time (default :data:`CHUNK`); yields
    ``(i, FrameResult)`` in order.

    Each chunk is assembled at once and handed to the multi-frame front door,
    :func:`musclefit.optim.solve_many`, whatever the backend: a backend with a batched
    path (``daqp``) sets the chunk up once; every frame it hands back, and every frame of
    the other backends, is solved by :class:`musclefit.optim.Solver`, warm-started from the
    previous frame, with its infeasibility check, fallback and reserves. The GH report and
    the residuals of the chunk are computed together, and an unsolved frame gets its
    diagnosis (:func:`musclefit.diagnose.diagnose`).
    """
    from .optim import ProblemBatch, solve_many
    from .optim.solve import frozen_record

    if weights is not None:
        unknown = [k for k in weights if k not in model.element_names]
        if unknown:
            raise ProblemError(f"weights name unknown muscle elements {unknown[:5]}; elements are e.g. "
                               f"{', '.join(model.element_names[:3])}")
        weights = {f"force.{k}": float(v) for k, v in weights.items()}
    if backend == "auto":
        backend = auto_backend(criterion)
    pcsa = model.pcsa * 1e-4
    lay = make_layout(model, conoid)
    k = lay.n_muscles
    force_rows, moment_rows = _rows(lay)
    group_idx = _group_index(model)
    prev = None
    nan3 = np.full(3, np.nan)
    unsolved = {r.name: np.full(len(r.unknowns), np.nan) for r in lay.reactions}
    # a reaction switched off in this run (the conoid without --passive) is reported as NaN
    off = {r.name: np.nan for r in lay.topology.reactions if r.name not in lay.blocks}
    unsolved.update(off)
    blocks = [(r.name, lay.blocks[r.name]) for r in lay.reactions]
    chunk = CHUNK if chunk is None else int(chunk)
    lp = None                       # the diagnosis LP, warm-started from one infeasible frame to the next
    for c0 in range(0, frames.n, chunk):
        sub = _slice_frames(frames, slice(c0, c0 + chunk))
        asm = assemble(model, sub, conoid=conoid, passive=passive, layout=lay)
        batch = ProblemBatch.from_assembled(asm, pcsa, gh_cone=gh_constraint, weights=weights)
        sols = list(solve_many(batch, criterion, backend, reserves=reserves, warm=prev))
        # the chunk's GH report and residuals at once (NaN where a frame has no answer)
        X = np.full((sub.n, lay.n), np.nan)
        Z = np.zeros((sub.n, asm.A.shape[1]))
        for j, s in enumerate(sols):
            if s.x is not None:
                X[j] = s.x
                if s.reserves is not None:
                    Z[j] = s.reserves
        res = np.einsum("nmj,nj->nm", asm.A, X) - asm.b + Z
        rf_all = np.abs(res[:, force_rows]).max(axis=1)
        rm_all = np.abs(res[:, moment_rows]).max(axis=1)
        ghf = X[:, lay.gh]
        ghg = np.einsum("nij,nj->ni", asm.glenoid_axes, ghf)
        cw = np.einsum("nij,nj->ni", asm.cone, ghf)
        with np.errstate(divide="ignore", invalid="ignore"):
            stab = np.where(ghg[:, 2] > 0, np.hypot(cw[:, 1], cw[:, 2]) / ghg[:, 2], np.inf)
        ghm = np.linalg.norm(ghf, axis=1)
        for j, s in enumerate(sols):
            note = s.fallback_note
            diag = None
            if s.status in ("infeasible", "optimal_with_reserves"):
                if lp is None:
                    lp = DiagnosisLP()
                diag = diagnose(batch.problem(j), group_idx, s.extras.get("gap_vector"), lp=lp)
                note = "; ".join(x for x in (diag.note(), note) if x)
            if s.x is not None:
                prev = s
                x = s.x
                reactions = dict(off)
                for name, sl in blocks:
                    reactions[name] = x[sl]
                reactions["gh_glenoid"] = ghg[j]
                r = frozen_record(FrameResult, dict(
                    status=s.status, objective=s.objective, tensions=x[:k], activations=s.activations,
                    reactions=reactions, gh_magnitude=float(ghm[j]), gh_stability=float(stab[j]),
                    residual_force=float(rf_all[j]), residual_moment=float(rm_all[j]), backend=s.backend, note=note,
                    build_time=s.build_time, solve_time=s.solve_time, gap=s.gap, reserves=s.reserves,
                    diagnosis=diag, passive_forces=asm.passive[j] if passive else None))
            else:
                r = frozen_record(FrameResult, dict(
                    status=s.status, objective=math.nan, tensions=None, activations=None,
                    reactions={**unsolved, "gh_glenoid": nan3}, gh_magnitude=math.nan, gh_stability=math.nan,
                    residual_force=math.nan, residual_moment=math.nan, backend=s.backend, note=note,
                    build_time=s.build_time, solve_time=s.solve_time, gap=s.gap, reserves=None, diagnosis=diag,
                    passive_forces=None))
            yield c0 + j, r


def solve_frames(model, frames: Frames, criterion: str = "activation2", backend: str = "auto",
                 gh_constraint: bool = True, conoid: bool = False, reserves: bool = False, weights=None,
                 progress=None, on_result=None, passive: bool = False) -> list[FrameResult]:
    """Solve every frame (see :func:`iter_solve`) and return the list of results."""
    out: list[FrameResult] = []
    for i, r in iter_solve(model, frames, criterion, backend, gh_constraint, conoid, reserves, weights, passive):
        out.append(r)
        if on_result is not None:
            on_result(i, r)
        if progress is not None:
            progress.update(1)
    return out


def auto_backend(criterion: str) -> str:
    """The backend ``auto`` picks for a motion: :func:`musclefit.optim.choose_backend`
    (DAQP for every criterion, the cubed one by SQP, the GH cone as an inscribed 32-facet
    polygon; Clarabel, exact cone, without DAQP; IPOPT when neither is installed)."""
    from .optim import choose_backend

    return choose_backend(criterion)


def solve_frame(model, frame: Frames, criterion: str = "activation2", backend: str = "auto", **kw) -> FrameResult:
    """Solve a single frame (a :class:`Frames` of length 1)."""
    if frame.n != 1:
        raise ProblemError(f"solve_frame takes one frame, got {frame.n}; use solve_frames")
    return solve_frames(model, frame, criterion, backend, **kw)[0]


@dataclass(frozen=True)
class ResultSchema:
    """The columns of a results table, by name: ``time``, ``status``, the numbers (in named
    blocks), ``note``, ``implausible`` and, when IK ran, the ``ik.*`` columns.

    ``blocks`` maps a block name (``objective``, ``posture``, ``force``, ``activation``,
    ``reaction`` (SC, AC, GH in the thorax frame), ``gh.glenoid``, ``gh.magnitude``,
    ``gh.stability``, ``st``, ``conoid``, ``residual``, ``reserve``, ``passive``) to its
    slice of :attr:`numeric`. The reaction and contact names come from the statics'
    :class:`~musclefit.statics.Layout`, the equation names from its equations.
    """

    numeric: tuple[str, ...]
    blocks: dict

    @property
    def columns(self) -> list[str]:
        return ["time", "status", *self.numeric]

    def width(self, name: str) -> int:
        sl = self.blocks[name]
        return sl.stop - sl.start


def result_schema(model, conoid: bool = False, reserves: bool = False, passive: bool = False) -> ResultSchema:
    """The :class:`ResultSchema` of a run with these options."""
    lay = make_layout(model, conoid)
    k = lay.n_muscles
    rb = reaction_blocks(lay)

    def cols(block):
        return tuple(c for name in rb[block] for c in lay.names[lay.blocks[name]])

    parts = [("objective", ("objective",)), ("posture", POSTURE_COLUMNS),
             ("force", lay.names[:k]), ("activation", tuple(f"activation.{e}" for e in model.element_names)),
             ("reaction", cols("reaction")),
             ("gh.glenoid", ("gh.glenoid.x", "gh.glenoid.y", "gh.glenoid.z")), ("gh.magnitude", ("gh.magnitude",)),
             ("gh.stability", ("gh.stability",)), ("st", cols("st"))]
    if rb["conoid"]:
        parts.append(("conoid", cols("conoid")))
    parts.append(("residual", ("residual.force", "residual.moment")))
    if reserves:
        parts.append(("reserve", tuple(f"reserve.{e}" for e in lay.eq_names)))
    if passive:  # the passive part of each group's force (sum over its elements), N
        parts.append(("passive", tuple(f"passive.{g}" for g in model.groups)))
    names: list[str] = []
    blocks = {}
    for name, cols in parts:
        blocks[name] = slice(len(names), len(names) + len(cols))
        names.extend(cols)
    return ResultSchema(tuple(names), blocks)


def result_columns(model, conoid: bool = False, reserves: bool = False, passive: bool = False) -> list[str]:
    """The columns of a results table before ``note`` (see :class:`ResultSchema`)."""
    return result_schema(model, conoid, reserves, passive).columns


def _group_index(model) -> dict[str, tuple[int, ...]]:
    """Muscle group -> indices of its elements."""
    index = {e: i for i, e in enumerate(model.element_names)}
    return {g: tuple(index[e] for e in els) for g, els in model.groups.items()}


class RowBuilder:
    """Results rows of a run, built from its :class:`FrameResult` objects a chunk at a
    time: :meth:`add` each solved frame, :meth:`flush` the rows gathered so far as a pandas
    table or :class:`~musclefit.results.ResultRows` (full columns: posture, plausibility, IK
    fit), whatever their number, so that
    an interrupted run writes the same columns as a complete one."""

    def __init__(self, model, kin, conoid: bool, reserves: bool, passive: bool, first_frame: int = 0):
        self.model = model
        self.kin = kin
        self.first = first_frame  # the recording's number of kin's first frame (rows are numbered so)
        self.schema = result_schema(model, conoid, reserves, passive)
        self.blocks = reaction_blocks(make_layout(model, conoid))
        self.passive = passive
        self.groups = list(_group_index(model).values())
        # group membership (groups x elements): the passive force of each group is one product
        self._members = np.zeros((len(self.groups), len(model.element_names)))
        for g, idx in enumerate(self.groups):
            self._members[g, list(idx)] = 1.0
        self._pending: list = []
        self.ik_columns: dict = {}
        self.ik_notes = None
        if kin.ik is not None:  # the fit of every frame: RMS and largest marker error, per-marker errors, flags
            it = kin.ik.columns()
            self.ik_columns = {c: np.asarray(v, dtype=float) for c, v in it.items()
                               if c.startswith("ik.") and np.asarray(v).dtype.kind in "biuf"}
            bad = np.asarray(it["ik.flagged"], bool)
            self.ik_notes = np.where(bad, [f"IK fit flagged ({st}): marker RMS {r * 1000:.1f} mm"
                                           for st, r in zip(it["ik.status"], it["ik.rms"])], "")

    def __len__(self) -> int:
        return len(self._pending)

    def add(self, i: int, r: FrameResult) -> None:
        """Frame ``i`` of ``kin`` (counted from its first frame)."""
        self._pending.append((i, r))

    def flush(self, raw: bool = False):
        """The rows added since the last flush (a pandas table; empty when none), or with
        ``raw`` the same rows as :class:`~musclefit.results.ResultRows` (numpy arrays, no
        pandas: what the streamed writer takes)."""
        done = self._pending
        sch, B = self.schema, self.schema.blocks
        n = len(done)
        idx = np.array([i for i, _ in done], dtype=int)
        rs = [r for _, r in done]
        v = np.full((n, len(sch.numeric)), np.nan)
        v[:, B["objective"]] = np.array([r.objective for r in rs], dtype=float).reshape(n, 1)
        v[:, B["posture"]] = self.kin.posture[idx]
        ok = [j for j, r in enumerate(rs) if r.tensions is not None]
        if ok:
            v[ok, B["force"]] = np.stack([rs[j].tensions for j in ok])
            v[ok, B["activation"]] = np.stack([rs[j].activations for j in ok])
        rx = [r.reactions for r in rs]
        for block in ("reaction", "st", "conoid"):
            names = self.blocks[block]
            if names and block in B:
                # one array per reaction (its column of the frames), not one concatenation per frame
                v[:, B[block]] = np.concatenate([np.array([x[r] for x in rx], dtype=float).reshape(n, -1)
                                                 for r in names], axis=1)
        v[:, B["gh.glenoid"]] = np.array([x["gh_glenoid"] for x in rx], dtype=float).reshape(n, 3)
        v[:, B["gh.magnitude"]] = np.array([r.gh_magnitude for r in rs], dtype=float).reshape(n, 1)
        v[:, B["gh.stability"]] = np.array([r.gh_stability for r in rs], dtype=float).reshape(n, 1)
        v[:, B["residual"]] = np.array([(r.residual_force, r.residual_moment) for r in rs], dtype=float
                                       ).reshape(n, 2)
        if "reserve" in B:
            for j, r in enumerate(rs):
                if r.reserves is not None:
                    v[j, B["reserve"]] = r.reserves
        if self.passive:
            p0 = B["passive"].start
            sel = [j for j, r in enumerate(rs) if r.passive_forces is not None and r.tensions is not None]
            if sel:
                v[sel, p0:p0 + len(self.groups)] = np.stack([rs[j].passive_forces for j in sel]) @ self._members.T
        time_ = self.kin.frames.time
        flags = self.kin.flags[idx]
        parts = [flags, [r.note for r in rs]]
        if self.ik_notes is not None:
            parts.insert(0, self.ik_notes[idx])
        t = ResultRows(time=np.asarray(time_, float)[idx] if time_ is not None else (idx + self.first).astype(float),
                       status=[r.status for r in rs], names=list(sch.numeric), block=v,
                       note=["; ".join(x for x in p if x) for p in zip(*parts)],
                       implausible=(flags != "").astype(float), extra={c: a[idx] for c, a in self.ik_columns.items()})
        self._pending = []  # only now: an interruption while building keeps the rows pending
        return t if raw else t.to_pandas()


KEEP_FRAME_RESULTS = 20000  # Results.frame_results is kept for motions up to this length
FLUSH = 2048  # rows handed to the sink at a time


@dataclass
class RunState:
    """What a run has done so far (read by the caller after an interruption): the girdle
    source, frames built and solved, hand loads seen, backends used, diagnoses of the
    unsolved frames, the implausible frames."""

    t0: float = field(default_factory=time.perf_counter)
    girdle: str | None = None
    cutoff: dict | None = None
    built: int = 0  # frames whose kinematics are built
    done: int = 0
    load_min: float = math.inf
    load_max: float = -math.inf
    used: set = field(default_factory=set)
    diagnoses: list = field(default_factory=list)
    implausible: int = 0
    first_implausible: tuple | None = None  # (frame, reason)
    partial_path: Path | None = None  # where the frames of an interrupted run were written
    complete_path: Path | None = None  # the complete results file, once written
    ik: object = None  # the IK fit (musclefit.ik.IKResult) when the girdle came from landmark IK

    def seen(self, first: int, kin) -> None:
        self.girdle = kin.girdle
        if kin.ik is not None:
            self.ik = kin.ik
        self.cutoff = kin.frames.cutoff
        self.built += kin.n
        load = np.asarray(kin.frames.hand_load, float)
        if load.size:
            self.load_min = min(self.load_min, float(load.min()))
            self.load_max = max(self.load_max, float(load.max()))
        bad = np.flatnonzero(kin.flags != "")
        if bad.size and self.first_implausible is None:
            self.first_implausible = (first + int(bad[0]), str(kin.flags[bad[0]]))
        self.implausible += int(bad.size)

    @property
    def hand_load(self) -> np.ndarray:
        return np.array([self.load_min, self.load_max]) if self.built else np.zeros(0)


def run_motion(model, motion, sink, *, criterion: str = "activation2", backend: str = "auto", mode: str = "static",
               girdle: str | None = None, hand_load_kg: float | None = None, gh_constraint: bool = True,
               conoid: bool | None = None, reserves: bool = False, weights=None, cutoff_hz: float | str = "auto",
               progress: bool = False, on_result=None, passive: bool = False, strict: bool = False,
               on_frames=None, state: RunState | None = None, raw_rows: bool = False, markers="auto") -> dict:
    """Solve every frame of ``motion``, handing the results rows to ``sink(table)`` a chunk
    at a time (in frame order), and return the run's metadata. ``table`` is a pandas table,
    or with ``raw_rows`` a :class:`~musclefit.results.ResultRows` (no pandas).

    Memory does not grow with the frames beyond the motion itself: the kinematics of a long
    static motion are built :data:`~musclefit.kinematics.KIN_CHUNK` frames at a time
    (:func:`~musclefit.kinematics.iter_kinematics`) and the rows go to the sink every
    :data:`FLUSH` frames. Whatever stops the loop (an error, KeyboardInterrupt), the rows
    of the frames solved so far are handed to the sink first, so an interrupted run keeps
    every solved frame; ``state`` then says how far it got. Arguments as
    :func:`solve_motion` (``on_frames(frames, girdle)`` is called for each chunk's frames).
    """
    state = state if state is not None else RunState()
    _check_arguments(model, motion, criterion, backend, mode, girdle, hand_load_kg, cutoff_hz)
    conoid_asked = conoid
    conoid = passive if conoid is None else bool(conoid)
    n = motion.n_frames
    chunks = iter_kinematics(model, motion, mode, girdle, hand_load_kg, cutoff_hz,
                             chunk=n if strict else KIN_CHUNK,  # strict: every frame checked before any solve
                             markers=markers)
    bar = None
    rows = None
    try:
        for first, kin in chunks:
            state.seen(first, kin)
            if strict and state.first_implausible is not None:
                i, why = state.first_implausible
                raise MotionDataError(f"{motion.row_of(i) if motion.rows is not None else motion.source}: frame {i} "
                                      f"is {why}; fix the data or run without --strict (the frame is then flagged)")
            if on_frames is not None:
                on_frames(kin.frames, kin.girdle)
            if progress and bar is None:
                from tqdm import tqdm

                # disable=None: no bar when stderr is not a terminal (logs, CI), nor for short motions
                bar = tqdm(total=n, unit="frame", file=sys.stderr, disable=None if n >= 50 else True)
            rows = RowBuilder(model, kin, conoid, reserves, passive, first)
            for i, r in iter_solve(model, kin.frames, criterion, backend, gh_constraint, conoid, reserves, weights,
                                   passive):
                rows.add(i, r)
                state.done += 1
                state.used.add(r.backend)
                if r.diagnosis is not None:
                    state.diagnoses.append(r.diagnosis)
                if on_result is not None:
                    on_result(first + i, r)
                if bar is not None:
                    bar.update(1)
                if len(rows) >= FLUSH:
                    sink(rows.flush(raw_rows))
            if len(rows):
                sink(rows.flush(raw_rows))
    finally:
        if bar is not None:
            bar.close()
        if rows is not None and len(rows):
            sink(rows.flush(raw_rows))
    meta = run_metadata(model, motion, state, criterion=criterion, backend=backend, mode=mode, girdle=girdle,
                        hand_load_kg=hand_load_kg, gh_constraint=gh_constraint, conoid=conoid,
                        reserves=reserves, passive=passive, cutoff_hz=cutoff_hz, weights=weights, markers=markers)
    meta["requested"]["conoid"] = conoid_asked
    return meta


def solve_motion(model, motion, criterion: str = "activation2", backend: str = "auto", mode: str = "static",
                 girdle: str | None = None, hand_load_kg: float | None = None, gh_constraint: bool = True,
                 conoid: bool | None = None, reserves: bool = False, weights=None, cutoff_hz: float | str = "auto",
                 progress: bool = False, on_result=None, passive: bool = False, on_frames=None,
                 strict: bool = False, markers="auto") -> Results:
    """Solve every frame of ``motion`` and return :class:`Results` (the whole table in
    memory; :func:`solve_motion_to_file` streams a long motion to a file instead).

    Parameters
    ----------
    model : ShoulderModel
    motion : musclefit.motion.Motion
    criterion : str
        ``activation2`` (default), ``stress2``, ``force2``, ``activation3``, ``minmax``.
    backend : str
        ``auto`` or a name from ``musclefit backends``.
    mode : {"static", "dynamic"}
    girdle : {None, "measured", "rhythm", "song2018", "closed-chain", "ik"}
        None: ``ik`` for a .trc or .c3d landmark file with the scapula's landmarks, else
        measured if the motion has clavicle and scapula angles, else rhythm (see
        :func:`musclefit.kinematics.fill_girdle` and :mod:`musclefit.ik`).
    markers : "auto", "opening", "model" or a path
        With the ``ik`` girdle, the markers fitted (:func:`musclefit.ik.choose_placement`):
        by default the model's placed markers if its file has them, else markers placed on
        the trial's opening static frames (OpenSim's MarkerPlacer), else the model's
        landmarks; a path names a static trial to place them on.
    on_result : callable, optional
        ``on_result(i, FrameResult)`` after each frame is solved (in frame order).
    on_frames : callable, optional
        ``on_frames(frames, girdle_used)`` once the frames are built, before solving.
    passive : bool
        The passive model: the muscles' passive force-length curve in their bounds and, unless
        ``conoid=False``, the conoid ligament (the passive structures that hold the clavicle's
        axial rotation; without it the passive muscle forces leave the clavicle's moment about
        its long axis to two clavicular trapezius elements).
    conoid : bool or None
        The conoid ligament (tension only); None (default): with ``passive``.
    cutoff_hz : float or "auto"
        Dynamic mode: the low-pass cut-off of the derivatives [Hz]; ``"auto"`` (default)
        chooses it per recording by Winter's residual analysis of the bone rotations
        (:mod:`musclefit.motion.residual`; 2.9-4.5 Hz on the shipped trials): a fixed 6 Hz passed
        enough differentiated landmark noise to swing the GH force by hundreds of newtons in
        a slow raise (benchmarks/dynamics_check.py).
    strict : bool
        Refuse a motion with a physiologically implausible frame (:data:`musclefit.kinematics.PLAUSIBLE`) before
        solving; by default such frames are solved and flagged (column ``implausible``).

    Returns
    -------
    Results
        ``metadata["wall_time_s"]`` is the time of this call: building the frames and
        solving them (not reading the motion nor loading the model).
    """
    import pandas as pd

    chunks: list = []
    frs: list = []
    state = RunState()

    def _on_result(i, r):
        if len(frs) <= KEEP_FRAME_RESULTS:
            frs.append(r)
        if on_result is not None:
            on_result(i, r)

    meta = run_motion(model, motion, chunks.append, criterion=criterion, backend=backend, mode=mode, girdle=girdle,
                      hand_load_kg=hand_load_kg, gh_constraint=gh_constraint, conoid=conoid, reserves=reserves,
                      weights=weights, cutoff_hz=cutoff_hz, progress=progress, on_result=_on_result, passive=passive,
                      strict=strict, on_frames=on_frames, state=state, markers=markers)
    if chunks:
        table = pd.concat(chunks, ignore_index=True)
    else:  # no frame: the columns alone
        cols = result_columns(model, passive if conoid is None else bool(conoid), reserves, passive)
        table = pd.DataFrame({c: pd.Series(dtype=object if c == "status" else float) for c in cols})
        table["note"] = pd.Series(dtype=object)
        table["implausible"] = pd.Series(dtype=float)
    return Results(table, meta, frs if len(frs) <= KEEP_FRAME_RESULTS else [])


def solve_motion_to_file(model, motion, path, *, force: bool = False, state: RunState | None = None,
                         shield=None, **options):
    """Solve ``motion`` and write its results to ``path`` as they come (memory flat in the
    number of frames). Returns ``(path, SummaryStats, metadata)``.

    ``shield``: a context manager factory under which every write runs (the CLI's, which
    holds SIGINT/SIGTERM until the write is complete). If the run stops early (an error,
    KeyboardInterrupt), the frames solved so far are kept: they are written to
    ``NAME.partial.EXT`` (marked partial, with the full columns and metadata) and the
    exception is raised again, with ``state`` telling how far the run got.
    """
    import contextlib

    from .results import ResultsWriter, SummaryStats

    shield = shield or contextlib.nullcontext
    state = state if state is not None else RunState()
    stats = SummaryStats(model)
    with ResultsWriter(path, force=force) as w:
        def sink(t):
            with shield():
                w.append(t)
                stats.update(t)

        try:
            meta = run_motion(model, motion, sink, state=state, raw_rows=True, **options)
        except BaseException:
            if w.rows:
                with shield():
                    meta = partial_metadata(model, motion, state, options)
                    out = Path(path)
                    state.partial_path = w.finish(meta, partial=True,
                                                  path=out.with_name(out.stem + ".partial" + out.suffix))
            raise
        with shield():  # a signal meanwhile is raised once the file is complete (state.complete_path)
            state.complete_path = w.finish(meta)
        return state.complete_path, stats, meta


def partial_metadata(model, motion, state: RunState, options: dict) -> dict:
    """The metadata of an interrupted run: as a complete run's, marked partial, with the
    frames done and the frames total."""
    o = dict(criterion="activation2", backend="auto", mode="static", girdle=None, hand_load_kg=None,
             gh_constraint=True, conoid=None, reserves=False, passive=False, cutoff_hz="auto", weights=None,
             markers="auto")
    o.update({k: v for k, v in options.items() if k in o})
    conoid = o["passive"] if o["conoid"] is None else bool(o["conoid"])
    meta = run_metadata(model, motion, state, criterion=o["criterion"], backend=o["backend"], mode=o["mode"],
                        girdle=o["girdle"], hand_load_kg=o["hand_load_kg"], gh_constraint=o["gh_constraint"],
                        conoid=conoid, reserves=o["reserves"], passive=o["passive"], cutoff_hz=o["cutoff_hz"],
                        weights=o["weights"], markers=o["markers"])
    meta["requested"]["conoid"] = o["conoid"]
    meta.update(partial=True, frames_done=state.done, frames_total=motion.n_frames)
    return meta


def _ik_metadata(model, ik) -> dict | None:
    """What a results file records of the landmark IK: the markers fitted and where they
    came from, and the fit's marker RMS (None when the girdle did not come from IK)."""
    if ik is None:
        return None
    if ik.placement is not None:
        fitted = dict(markers="placed", placement=ik.placement.metadata())
    elif getattr(model.spec, "markers", None):
        fitted = dict(markers=f"the model's own ([markers] of {Path(str(model.spec.path)).name})")
    else:
        fitted = dict(markers="the model's bony landmarks (no marker placement)")
    rms = np.asarray(ik.rms, float)
    return dict(**fitted, fitted=list(ik.markers), rms_median_mm=round(float(np.nanmedian(rms)) * 1e3, 3),
                rms_max_mm=round(float(np.nanmax(rms)) * 1e3, 3), threshold_mm=ik.threshold_m * 1e3,
                flagged=int(np.sum(ik.flagged)))


def _check_arguments(model, motion, criterion, backend, mode, girdle, hand_load_kg, cutoff_hz) -> None:
    """The front door's argument checks, before any work: types and names, with what to give."""
    import difflib

    from .model.osim_shoulder import OsimShoulderModel
    from .model.shoulder import ShoulderModel
    from .motion import Motion
    from .optim.criteria import criteria

    if not isinstance(model, (ShoulderModel, OsimShoulderModel)):
        raise ProblemError(f"model: expected a ShoulderModel from musclefit.load_model(), got {type(model).__name__}")
    if not isinstance(motion, Motion):
        raise ProblemError(f"motion: expected a Motion from musclefit.read_motion(), got {type(motion).__name__}")
    if not isinstance(criterion, str) or criterion not in criteria:
        near = difflib.get_close_matches(str(criterion), list(criteria), n=1)
        raise ProblemError(f"unknown criterion {criterion!r}" + (f" (did you mean {near[0]!r}?)" if near else "")
                           + f"; the criteria are {', '.join(criteria)}")
    if not isinstance(backend, str):
        raise ProblemError(f"backend: expected a name ('auto' or one of 'musclefit backends'), got {backend!r}")
    if mode not in ("static", "dynamic"):
        raise ProblemError(f"mode {mode!r} is not 'static' or 'dynamic'")
    if girdle is not None and girdle not in GIRDLE_SOURCES:
        near = difflib.get_close_matches(str(girdle), GIRDLE_SOURCES, n=1)
        raise ProblemError(f"girdle source {girdle!r}" + (f" (did you mean {near[0]!r}?)" if near else "")
                           + f" is not one of {', '.join(GIRDLE_SOURCES)}")
    if hand_load_kg is not None and (not isinstance(hand_load_kg, (int, float)) or isinstance(hand_load_kg, bool)):
        raise ProblemError(f"hand load {hand_load_kg!r}: give a mass in kg (a number >= 0)")
    if mode == "dynamic" and cutoff_hz != "auto" and (not isinstance(cutoff_hz, (int, float))
                                                      or isinstance(cutoff_hz, bool) or not cutoff_hz > 0):
        raise ProblemError(f"cut-off {cutoff_hz!r} Hz: give a positive frequency or 'auto' (a residual analysis "
                           "of the recording chooses it)")


def _plausibility_lines(state: RunState) -> list[str]:
    if not state.implausible:
        return []
    i, why = state.first_implausible
    return [f"{state.implausible} frames are physiologically implausible (column 'implausible', reasons in 'note'); "
            f"first: frame {i}, {why[len('implausible: '):]}; check the data (--strict refuses them)"]


def run_metadata(model, motion, state: RunState, *, criterion, backend, mode, girdle, hand_load_kg,
                 gh_constraint, conoid, reserves, passive, cutoff_hz, weights=None, markers="auto") -> dict:
    """What a run used (the top level) and, under ``requested``, what its caller asked for.

    The hand load is the frames' own (the file's ``load.hand_kg`` or the override), as
    its minimum and maximum over the frames built; the girdle is the source used.
    """
    load = state.hand_load
    return dict(
        musclefit_version=__version__, model=model.name, model_file=str(model.spec.path),
        elements=model.n_elements, parameter_set=model.spec.parameter_set, criterion=criterion,
        backend=backend if backend != "auto" else f"auto ({auto_backend(criterion)})",
        mode=mode, girdle=state.girdle, gh_constraint="cone" if gh_constraint else "none", conoid=conoid,
        reserves=reserves, passive=passive,
        cutoff_hz=(state.cutoff or {}).get("cutoff_hz") if mode == "dynamic" else None,
        cutoff=state.cutoff if mode == "dynamic" else None,
        motion=str(motion.source), frames=motion.n_frames,
        hand_load_kg=dict(min=float(load.min()), max=float(load.max())) if load.size else None,
        hand_load_source="override" if hand_load_kg is not None else (
            "motion file (load.hand_kg)" if motion.hand_load_kg is not None else "none (0 kg)"),
        ik=_ik_metadata(model, state.ik),
        requested=dict(criterion=criterion, backend=backend, mode=mode, girdle=girdle, hand_load_kg=hand_load_kg,
                       gh_constraint=gh_constraint, conoid=conoid, reserves=reserves, passive=passive,
                       cutoff_hz=cutoff_hz, weights=None if weights is None else "custom", markers=str(markers)),
        backends_used=sorted(state.used), wall_time_s=time.perf_counter() - state.t0,
        diagnosis=summarise_diagnoses(state.diagnoses) + _plausibility_lines(state),
    )
