r"""musclefit against its peers on the same subject, model and trials (issue 18, part 3).

Three answers to one question, the muscle forces of the Seth 2019 thoracoscapular shoulder
model (the subject-scaled model, without and with 2 kg in the hand) in the Seth 2019 /
Belli 2023 trials ABD01, ABD21 (2 kg), FLX01 and FLX21:

``mf``: **musclefit** on the ``.osim`` model itself (:func:`musclefit.load_model`), every
    ``frame_step``-th row of the inverse-kinematics file ``<ik_dir>/<TRIAL>.mot`` as it is
    (no filter), static, the defaults of :func:`musclefit.solve_motion` (sum of squared
    activations, activation in [0, 1], no passive force, the GH stability cone on).
``os``: **OpenSim 4.6 StaticOptimization** run here (``benchmarks/seth_opensim_so.py``;
    ``<opensim_dir>/<TRIAL>.csv.gz``, mode ``quasistatic``: its README says which problem
    it solves: sum of squared activations, activation in [0.01, 1], active force only,
    force-velocity 1, coordinates low-passed at 6 Hz and assembled, no GH constraint).
``rmrgh``, ``rmrnogh``: the **rapid muscle redundancy (RMR) solver**'s published results
    for these trials, with and without its GH-stability constraint (Belli et al. 2023;
    ``datasets/sources/rmr2023/``, copies of the repository's ``Results/``). RMR stores
    activations only. Its muscle force is (rmr-solver ``RMR_analysis.m``,
    ``findInducedAccelerationsForceMomentsGH.m``)

    .. math:: F_m = a_m\,F_{0,m} f_L f_V \cos\varphi + F_{0,m} f_P \cos\varphi

    at RMR's own state: the IK coordinates low-passed by a 4th-order Butterworth filter at
    3 Hz run forwards and backwards (MATLAB ``filtfilt``), speeds and accelerations by
    ``gradient``, rigid tendon, Millard's curves, **with** force-velocity and **with** the
    passive force. The per-frame multipliers ``F0 fL fV cos(phi)`` and ``F0 fP cos(phi)``
    were computed once with OpenSim 4.6 at that state (:func:`derive_rmr_with_opensim`,
    ``python -m musclefit.studies.peers derive-rmr``) and are shipped in
    ``datasets/sources/rmr2023/derived/``; the study reads them (no OpenSim at run time).
    The same replay gives RMR's GH force as RMR computes it (the GH joint's reaction, with
    inertia and RMR's coordinate actuators) and how well the replay meets RMR's target
    accelerations (the check that the state was rebuilt right).

Frames are matched by time (the IK file's ``time``; OpenSim's ``time`` column; RMR's row
``i`` is the IK row ``i``, 100 Hz from the IK file's first time).

Group forces are sums of the element tensions of musclefit groups (``[parameters.groups]``:
label -> musclefit group names of the Seth model, the element names being OpenSim's muscle
names). Per trial, group and pair of peers: RMS difference, Pearson correlation and mean
difference of the group force over the frames both solved.

GH force: musclefit's and OpenSim's own; RMR's from the replay; and, with musclefit's
equations, from RMR's muscle forces: with the forces fixed, the 18 equilibrium equations of
clavicle, scapula and arm at RMR's posture, :math:`A_R r = b - A_F F`, are solved for the 12
reaction unknowns ``r`` (SC 4, scapulothoracic 2, AC 3, GH 3) by least squares, unweighted
(N and N m); the residual (force rows in N, moment rows in N m) is what the static
equations cannot balance: RMR's inertia terms, its coordinate actuators and any
difference between the two codes' reading of the model. The same least squares on
OpenSim's quasi-static forces at OpenSim's coordinates is the calibration (there the
forces are statically consistent).

Quantities, per trial ``<T>``, peer ``<p>`` in ``mf, os, rmrgh, rmrnogh``, pair ``<pq>`` in
``mf_os, mf_rmrgh, mf_rmrnogh, os_rmrgh, os_rmrnogh`` and group ``<g>`` (the labels of
``[parameters.groups]`` and ``all``); auxiliary series, to explain the differences only:
``rmrgh_active``, ``rmrnogh_active`` (RMR's force less its passive part) and ``mf_nocone``
(musclefit without its GH cone), with the pairs ``mf_rmrgh_active`` and
``mf_nocone_rmrnogh_active``:

- ``<T>_frames``, ``<T>_mf_solved``, ``<T>_mf_nocone_solved``, ``<T>_os_solved``,
  ``<T>_compared`` (frames of the musclefit run, solved by musclefit, by OpenSim, by both);
- ``<T>_<g>_mean_<p>_N`` (also for the auxiliary series), ``<T>_<g>_rmr_passive_mean_N``;
  ``<T>_<g>_<pq>_rms_N``, ``<T>_<g>_<pq>_r``, ``<T>_<g>_<pq>_mean_diff_N`` (first minus
  second); ``<T>_all_rmr_passive_below_30_N``, ``..._above_60_N`` (by musclefit's
  humerothoracic elevation), ``<T>_rotator_cuff_rmr_gh_effect_below_30_N``, ``..._above_60_N``
  (RMR's rotator cuff with minus without its GH constraint);
- ``<T>_gh_peak_<p>_N``, ``<T>_gh_mean_<p>_N`` (RMR: the replay; also ``mf_nocone``),
  ``<T>_gh_<pq>_rms_N``, ``<T>_gh_<pq>_r``; by least squares, for ``<s>`` in ``rmrgh,
  rmrnogh, os``: ``<T>_gh_peak_<s>_ls_N``, ``<T>_<s>_ls_vs_own_gh_rms_N`` (against the replay,
  or OpenSim's own GH), ``<T>_<s>_ls_residual_force_median_N``, ``..._max_N``,
  ``<T>_<s>_ls_residual_moment_median_Nm``, ``..._max_Nm``; ``<T>_gh_peak_rmrgh_active_ls_N``,
  ``<T>_gh_mean_rmrgh_active_ls_N`` (and ``rmrnogh``): RMR's GH force without its passive part;
- ``<T>_os_floor_force_mean_N`` (what OpenSim's activation floor of 0.01 alone carries:
  sum of 0.01 x strength), ``<T>_os_at_floor_fraction`` (muscle-frames at the floor);
  ``<T>_strength_ratio_median`` and ``<T>_strength_ratio_p90`` (|musclefit's strength /
  OpenSim's - 1| at OpenSim's coordinates: De Groote's force-length curve and true
  pennation against Millard's curve and OpenSim's pennation);
- per RMR condition ``<c>`` in ``withGH, withoutGH``: ``<T>_<c>_replay_accel_mismatch_median``,
  ``..._max`` (rad/s^2), ``<T>_<c>_replay_mismatch_force_median_Nm``, ``..._max_Nm``,
  ``<T>_<c>_max_shoulder_reserve_Nm``; ``<T>_rmr_fv_min``, ``<T>_rmr_fv_max``;
- ``<T>_os_dynamic_gh_peak_N`` (OpenSim's dynamic mode, for context);
- time per frame: ``<T>_mf_ms_per_frame`` (measured in this run: machine-dependent, never
  stored), ``<T>_os_ms_per_frame`` (OpenSim's steady time per frame from its own run),
  ``<T>_rmrgh_ms_per_frame``, ``<T>_rmrnogh_ms_per_frame`` (published total time over the
  trial's frames, another machine), ``<T>_cmc_ms_per_frame`` (published CMC wall time).

CMC (the third method of the RMR paper) is not compared on forces: its force and state
files of these trials are not in the stored copy of the repository (see the data README).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import pathlib
import re
import time
import types
import xml.etree.ElementTree as ET

import numpy as np

from ..errors import MusclefitError
from ._common import param, plt, write_report

SOLVED = ("optimal", "optimal_with_reserves")
ROOT = pathlib.Path(__file__).resolve().parents[2]
CONDITIONS = ("withGH", "withoutGH")
PEERS = ("mf", "os", "rmrgh", "rmrnogh")
PEER_LABEL = {"mf": "musclefit", "os": "OpenSim SO", "rmrgh": "RMR with GH", "rmrnogh": "RMR without GH"}
PEER_OF_CONDITION = {"withGH": "rmrgh", "withoutGH": "rmrnogh"}
PAIRS = (("mf", "os"), ("mf", "rmrgh"), ("mf", "rmrnogh"), ("os", "rmrgh"), ("os", "rmrnogh"))
#: auxiliary series, to explain the differences: RMR's force without its passive part, and
#: musclefit without its GH cone (the like-for-like of RMR without GH)
AUX = ("rmrgh_active", "rmrnogh_active", "mf_nocone")
AUX_LABEL = {"rmrgh_active": "RMR with GH, active part", "rmrnogh_active": "RMR without GH, active part",
             "mf_nocone": "musclefit without the GH cone"}
AUX_PAIRS = (("mf", "rmrgh_active"), ("mf_nocone", "rmrnogh_active"))
#: the file name of an RMR result in the repository (``Results/RMR analysis/100 Hz/<cond>/``)
RMR_FILE = "muscle_activations_Seth2019_experiment_{trial}.mat"
#: the order of the 18 trials in ``tOptim_*.mat`` (18 x 1, no labels): an inference. The
#: runs were started on the files chosen in one ``uigetfile`` dialogue
#: (``main_analyse_dataset.m``), which lists them alphabetically; the per-frame time is then
#: near constant (0.20 to 0.22 s) over all 18 trials, as it should be for one solver.
TIMING_ORDER = ("ABD01", "ABD02", "ABD03", "ABD21", "ABD22", "ABD23", "FLX01", "FLX02", "FLX03", "FLX21", "FLX22",
                "FLX23", "SHRUG01", "SHRUG02", "SHRUG03", "SHRUG21", "SHRUG22", "SHRUG23")
#: RMR's coordinate filter (``loadFilterCropArray.m``): Butterworth order and cut-off
RMR_FILTER_ORDER = 4
RMR_CUTOFF_HZ = 3.0


# --------------------------------------------------------------------------- readers
def mat_string_arrays(path) -> list[list[str]]:
    """The MATLAB ``string`` arrays of a ``.mat`` file that scipy cannot read.

    A ``string`` array is stored as an opaque MCOS object in the file's function workspace;
    its data are little-endian 64-bit words ``1, 2, rows, cols, len_1 .. len_n`` followed by
    the characters in UTF-16. This finds every such 1 x n array whose characters are
    printable.
    """
    import scipy.io as sio

    d = sio.loadmat(path)
    if "__function_workspace__" not in d:
        return []
    buf = d["__function_workspace__"].tobytes()
    found, seen = [], set()
    for off in range(8):
        nw = (len(buf) - off) // 8
        w = np.frombuffer(buf, "<u8", count=nw, offset=off)
        for j in np.flatnonzero((w[:-4] == 1) & (w[1:-3] == 2) & (w[2:-2] == 1)):
            n = int(w[j + 3])
            if not 0 < n < 100000 or j + 4 + n > nw:
                continue
            lens = w[j + 4:j + 4 + n]
            if np.any(lens == 0) or np.any(lens > 10000):
                continue
            start = off + 8 * (j + 4 + n)
            end = start + 2 * int(lens.sum())
            if end > len(buf):
                continue
            try:
                text = buf[start:end].decode("utf-16-le")
            except UnicodeDecodeError:
                continue
            if not text.isprintable():
                continue
            names, p = [], 0
            for L in lens:
                names.append(text[p:p + int(L)])
                p += int(L)
            if start not in seen:
                seen.add(start)
                found.append(names)
    return found


@dataclasses.dataclass(frozen=True)
class RmrResult:
    """One published RMR result (``Results/RMR analysis/100 Hz/<cond>/<file>.mat``).

    ``activations`` (n, 33) in the model's muscle order (``muscles``), ``controls`` (n, 17)
    of the model's coordinate actuators in the model's actuator order (the file labels
    these columns with the IK file's coordinate names, which are in another order: see
    :func:`osim_actuators`), ``serratus_mean`` (n,) (column 51, added by the authors' script
    ``average_serratus_anterior.m``), ``labels`` (the file's own ``muscle_order``),
    ``frequency`` (Hz), ``path``.
    """

    activations: np.ndarray
    controls: np.ndarray
    serratus_mean: np.ndarray
    muscles: tuple
    labels: tuple
    frequency: float
    path: str

    @property
    def n(self) -> int:
        return len(self.activations)

    def time(self, t0: float = 0.0) -> np.ndarray:
        """Row times: ``t0 + i / frequency``."""
        return t0 + np.arange(self.n) / self.frequency


def read_rmr(path, n_muscles: int = 33) -> RmrResult:
    """Read an RMR result file (``xsol``, ``muscle_order``, ``frequency_solution``).

    Raises
    ------
    MusclefitError
        A missing file, no ``xsol``, or a shape that is not n x (muscles + 17 + 1).
    """
    import scipy.io as sio

    path = pathlib.Path(path)
    if not path.is_file():
        raise MusclefitError(f"{path}: no such RMR result file (see datasets/sources/rmr2023/README.md)")
    d = sio.loadmat(path)
    if "xsol" not in d:
        raise MusclefitError(f"{path}: no 'xsol' in the file: not an RMR result")
    x = np.asarray(d["xsol"], float)
    if x.ndim != 2 or x.shape[1] != n_muscles + 17 + 1:
        raise MusclefitError(f"{path}: xsol is {x.shape}, expected frames x {n_muscles + 18}")
    labels = next((a for a in mat_string_arrays(path) if len(a) == n_muscles + 17), [])
    freq = float(np.asarray(d.get("frequency_solution", [[100]])).ravel()[0])
    return RmrResult(activations=x[:, :n_muscles], controls=x[:, n_muscles:n_muscles + 17], serratus_mean=x[:, -1],
                     muscles=tuple(labels[:n_muscles]), labels=tuple(labels), frequency=freq, path=str(path))


def osim_actuators(osim_path) -> list[dict]:
    """The model's actuators in ForceSet order: name, kind, coordinate, optimal_force.

    OpenSim's ``Model.getActuators()`` lists them in this order; RMR's ``xsol`` columns
    follow it (muscles first, then the CoordinateActuators).
    """
    root = ET.parse(osim_path).getroot()
    fs = root.find(".//ForceSet/objects")
    out = []
    for el in list(fs) if fs is not None else []:
        if el.tag == "CoordinateActuator":
            out.append(dict(name=el.get("name"), kind=el.tag, coordinate=(el.findtext("coordinate") or "").strip(),
                            optimal_force=float(el.findtext("optimal_force") or "nan")))
        elif "Muscle" in el.tag or el.tag == "PathActuator":
            out.append(dict(name=el.get("name"), kind=el.tag, coordinate="", optimal_force=float("nan")))
    return out


def read_rmr_timing(path, trial: str, order=TIMING_ORDER) -> float:
    """Total RMR solve time of ``trial`` (s) from ``tOptim_*.mat`` (18 x 1; order :data:`TIMING_ORDER`)."""
    import scipy.io as sio

    d = sio.loadmat(path)
    key = next((k for k in d if not k.startswith("__")), None)
    v = np.asarray(d[key], float).ravel()
    if len(v) != len(order):
        raise MusclefitError(f"{path}: {len(v)} times, expected {len(order)} (one per trial)")
    if trial not in order:
        raise MusclefitError(f"{path}: no time for trial {trial!r}")
    return float(v[order.index(trial)])


def read_cmc_timings(path) -> dict[str, tuple[float, float]]:
    """``CMC_Timings_allRun_3Hz_2022.txt``: trial -> (wall seconds, seconds of motion)."""
    out = {}
    for m in re.finditer(r"CMC for (\w+) took ([\d.]+)s for ([\d.]+)s", pathlib.Path(path).read_text()):
        out[m.group(1).upper()] = (float(m.group(2)), float(m.group(3)))
    return out


def read_opensim_so(path):
    """OpenSim's SO results of one trial: (quasistatic rows, dynamic rows), pandas."""
    import pandas as pd

    path = pathlib.Path(path)
    if not path.is_file():
        raise MusclefitError(f"{path}: no such file; OpenSim's results are written by benchmarks/seth_opensim_so.py")
    t = pd.read_csv(path)
    return (t[t["mode"] == "quasistatic"].reset_index(drop=True), t[t["mode"] == "dynamic"].reset_index(drop=True))


# --------------------------------------------------------------------------- RMR's state
def matlab_lowpass(x, fs: float, fc: float = RMR_CUTOFF_HZ, order: int = RMR_FILTER_ORDER) -> np.ndarray:
    """MATLAB's ``filtfilt(butter(order, fc / (fs / 2)), x)``: zero-phase Butterworth low-pass.

    MATLAB pads each end by ``3 (nfilt - 1)`` samples reflected about the end value (odd
    extension) and starts each pass from the filter's steady state; scipy's ``filtfilt``
    with ``padtype="odd"`` and that ``padlen`` does the same.
    """
    import scipy.signal as ss

    b, a = ss.butter(order, fc / (fs / 2.0))
    return ss.filtfilt(b, a, np.asarray(x, float), padtype="odd", padlen=3 * (max(len(a), len(b)) - 1))


def rmr_coordinates(coordinates: dict, fs: float, fc: float = RMR_CUTOFF_HZ) -> tuple[dict, dict, dict]:
    """RMR's coordinates, speeds and accelerations from the IK coordinates (radians, metres).

    Filtered by :func:`matlab_lowpass`; speeds and accelerations by ``numpy.gradient``
    (MATLAB's ``gradient``: central differences, one-sided at the ends), as ``RMR_analysis.m``.
    """
    dt = 1.0 / fs
    q = {k: matlab_lowpass(v, fs, fc) for k, v in coordinates.items()}
    u = {k: np.gradient(v, dt) for k, v in q.items()}
    a = {k: np.gradient(v, dt) for k, v in u.items()}
    return q, u, a


# --------------------------------------------------------------------------- comparison
def align_times(t_ref, t, tol: float = 1e-3) -> np.ndarray:
    """For each time of ``t_ref``, the index of the nearest time of ``t`` (-1 if none within ``tol``)."""
    t_ref = np.asarray(t_ref, float)
    t = np.asarray(t, float)
    if len(t) == 0:
        return np.full(len(t_ref), -1)
    order = np.argsort(t)
    ts = t[order]
    j = np.clip(np.searchsorted(ts, t_ref), 1, max(len(ts) - 1, 1))
    j0 = np.clip(j - 1, 0, len(ts) - 1)
    j1 = np.clip(j, 0, len(ts) - 1)
    pick = np.where(np.abs(ts[j0] - t_ref) <= np.abs(ts[j1] - t_ref), j0, j1)
    idx = order[pick]
    return np.where(np.abs(t[idx] - t_ref) <= tol, idx, -1)


def group_elements(model_groups: dict, groups: dict, src: str = "groups") -> dict[str, tuple]:
    """Label -> element names, from label -> musclefit group names (``model.groups``)."""
    out = {}
    for label, names in groups.items():
        if isinstance(names, str):
            names = [names]
        els = []
        for g in names:
            if g not in model_groups:
                raise MusclefitError(f"{src}: group {label!r}: {g!r} is not a muscle group of the model "
                                     f"({', '.join(model_groups)})")
            els.extend(model_groups[g])
        out[str(label)] = tuple(els)
    return out


def group_sums(F: np.ndarray, element_names, groups: dict[str, tuple]) -> dict[str, np.ndarray]:
    """Per-frame sums of the columns of ``F`` (frames x elements) of each group, and ``all``."""
    idx = {e: i for i, e in enumerate(element_names)}
    out = {g: F[:, [idx[e] for e in els]].sum(axis=1) for g, els in groups.items()}
    out["all"] = F.sum(axis=1)
    return out


def pair_stats(a, b, mask=None) -> dict[str, float]:
    """RMS of a - b, Pearson r, mean of a - b and the number of frames (finite in both, and ``mask``)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if mask is not None:
        ok &= np.asarray(mask, bool)
    n = int(ok.sum())
    if n == 0:
        return dict(rms=float("nan"), r=float("nan"), mean_diff=float("nan"), n=0)
    d = a[ok] - b[ok]
    r = float("nan")
    if n > 1 and np.std(a[ok]) > 0 and np.std(b[ok]) > 0:
        r = float(np.corrcoef(a[ok], b[ok])[0, 1])
    return dict(rms=float(np.sqrt(np.mean(d ** 2))), r=r, mean_diff=float(np.mean(d)), n=n)


def reactions_least_squares(A: np.ndarray, b: np.ndarray, F: np.ndarray, k: int, force_rows) -> dict:
    r"""The reactions that best balance given muscle forces, frame by frame.

    Solves :math:`\min_r \| A_R r - (b - A_F F) \|_2` with ``A_F = A[:, :, :k]``, ``A_R =
    A[:, :, k:]`` (unweighted rows: forces in N, moments in N m).

    Parameters
    ----------
    A : (n, m, k + p)
        Equilibrium matrices (``statics.assemble``).
    b : (n, m)
    F : (n, k)
        Muscle tensions (N).
    force_rows : sequence of bool (m,)
        Which equations are force balances (the others are moment balances).

    Returns
    -------
    dict
        ``r`` (n, p), ``residual`` (n, m), ``residual_force`` (n,) norm of the force rows (N),
        ``residual_moment`` (n,) norm of the moment rows (N m), ``rank`` (n,).
    """
    A = np.asarray(A, float)
    n, m, _ = A.shape
    fr = np.asarray(force_rows, bool)
    R = np.full((n, A.shape[2] - k), np.nan)
    res = np.full((n, m), np.nan)
    rank = np.zeros(n, int)
    for i in range(n):
        if not np.all(np.isfinite(F[i])):
            continue
        rhs = b[i] - A[i, :, :k] @ F[i]
        sol, _, rk, _ = np.linalg.lstsq(A[i, :, k:], rhs, rcond=None)
        R[i] = sol
        rank[i] = rk
        res[i] = rhs - A[i, :, k:] @ sol
    return dict(r=R, residual=res, residual_force=np.linalg.norm(res[:, fr], axis=1),
                residual_moment=np.linalg.norm(res[:, ~fr], axis=1), rank=rank)


def _frames_from_coordinates(model, coordinates: dict, times, source: str):
    motion = types.SimpleNamespace(coordinates=coordinates, n_frames=len(times), source=source,
                                   time=np.asarray(times, float), hand_load_kg=None)
    return model.frames_from_motion(motion, 0.0)


def gh_from_forces(model, frames, F: np.ndarray, asm=None) -> dict:
    """GH force (N) from given muscle forces by :func:`reactions_least_squares`, with the residual.

    ``asm``: the frames' ``statics.assemble(model, frames)``, if already built (reused for
    several force sets at one posture). Returns the least-squares dict with ``gh`` (n, 3)
    in the thorax frame, ``gh_magnitude`` (n,) and ``strength`` (n, k): musclefit's largest
    tension of each element at these frames (N; active only, as the study solves).
    """
    from .. import statics

    asm = asm if asm is not None else statics.assemble(model, frames)
    lay = asm.layout
    k = lay.n_muscles
    force_rows = [".force." in e for e in lay.eq_names]
    ls = reactions_least_squares(asm.A, asm.b, F, k, force_rows)
    gh = ls["r"][:, lay.blocks["gh"].start - k:lay.blocks["gh"].stop - k]
    ls["gh"] = gh
    ls["gh_magnitude"] = np.linalg.norm(gh, axis=1)
    ls["strength"] = asm.ub[:, :k]
    return ls


# --------------------------------------------------------------------------- the derived data
def derive_rmr_with_opensim(trials=("ABD01", "ABD21", "FLX01", "FLX21"), rmr_dir=None, ik_dir=None, models=None,
                            out_dir=None, progress=print) -> list[pathlib.Path]:
    """RMR's per-frame muscle multipliers and its GH force, replayed with OpenSim 4.6.

    Needs the optional ``opensim`` package; run once by the maintainer (``python -m
    musclefit.studies.peers derive-rmr``), the output is shipped. For each trial, at RMR's
    state (:func:`rmr_coordinates`; coordinates set without assembly, as RMR does; tendons
    rigid, activation dynamics off; muscles equilibrated), every frame:

    - ``active.<m>`` = F0 fL fV cos(phi) and ``passive.<m>`` = F0 fP cos(phi) (N), ``fv.<m>``,
      from ``Millard2012EquilibriumMuscle``'s getters as ``RMR_analysis.m`` reads them;
    - per condition ``<c>`` (withGH, withoutGH): every muscle's force overridden by
      ``a active + passive`` and every coordinate actuator's by control x optimal force,
      realised to accelerations: ``gh.<c>.{x,y,z,magnitude}`` (the GH joint's reaction on
      its parent, the scapula, in ground, as RMR computes it) and ``accel_mismatch.<c>``,
      the largest |udot - udot target| over the 9 shoulder coordinates (rad/s^2), and
      ``accel_mismatch_generalized_force.<c>``, the largest shoulder component of
      M (udot - udot target) (N m; M the mass matrix): how well the rebuilt state reproduces
      RMR's own problem.

    Writes ``<out_dir>/<TRIAL>_rmr_replay.csv.gz`` and ``provenance.json``.
    """
    import datetime

    import opensim as osim
    import pandas as pd

    from ..motion import read_motion

    rmr_dir = pathlib.Path(rmr_dir or ROOT / "datasets" / "sources" / "rmr2023")
    ik_dir = pathlib.Path(ik_dir or ROOT / "datasets" / "sources" / "seth2019" / "ik")
    out_dir = pathlib.Path(out_dir or rmr_dir / "derived")
    out_dir.mkdir(parents=True, exist_ok=True)
    mdir = ROOT / "datasets" / "sources" / "seth2019" / "models"
    models = models or {t: mdir / ("seth2019_TSM_subject_2kgWeight.osim" if t[3] == "2" else
                                   "seth2019_TSM_subject_noWeight.osim") for t in trials}
    sha = lambda p: hashlib.sha256(pathlib.Path(p).read_bytes()).hexdigest()  # noqa: E731
    prov = dict(written=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                opensim_version=osim.GetVersionAndDate(), command="python -m musclefit.studies.peers derive-rmr",
                filter=f"Butterworth order {RMR_FILTER_ORDER}, {RMR_CUTOFF_HZ} Hz, filtfilt (MATLAB padding)",
                trials={})
    written = []
    for trial in trials:
        t0 = time.perf_counter()
        ik = ik_dir / f"{trial}.mot"
        motion = read_motion(ik)
        fs = 1.0 / float(np.median(np.diff(motion.time)))
        q, u, udot = rmr_coordinates(motion.coordinates, fs)
        model = osim.Model(str(models[trial]))
        muscles = model.getMuscles()
        nm = muscles.getSize()
        mus = [osim.Millard2012EquilibriumMuscle.safeDownCast(muscles.get(i)) for i in range(nm)]
        for m in mus:
            m.set_ignore_tendon_compliance(True)
            m.set_ignore_activation_dynamics(True)
        state = model.initSystem()
        acts = model.getActuators()
        na = acts.getSize()
        sacts = [osim.ScalarActuator.safeDownCast(acts.get(i)) for i in range(na)]
        for a in sacts:
            a.overrideActuation(state, True)
        opt = np.array([osim.CoordinateActuator.safeDownCast(acts.get(i)).getOptimalForce() for i in range(nm, na)])
        names = [muscles.get(i).getName() for i in range(nm)]
        coords = model.getCoordinateSet()
        cnames = [coords.get(i).getName() for i in range(coords.getSize())]
        glen = model.getJointSet().get("GlenoHumeral")
        F0 = np.array([m.getMaxIsometricForce() for m in mus])
        rmr = {c: read_rmr(rmr_dir / c / RMR_FILE.format(trial=trial), nm) for c in CONDITIONS}
        for c, r in rmr.items():
            if r.n != motion.n_frames:
                raise MusclefitError(f"{r.path}: {r.n} rows, the IK file {ik} has {motion.n_frames}")
            if r.muscles and tuple(r.muscles) != tuple(names):
                raise MusclefitError(f"{r.path}: muscle order differs from the model's")
        n = motion.n_frames
        cols = {"frame": np.arange(n), "time": motion.time}
        act_all = np.zeros((n, nm))
        pas_all = np.zeros((n, nm))
        fv_all = np.zeros((n, nm))
        gh = {c: np.zeros((n, 3)) for c in CONDITIONS}
        mis = {c: np.zeros(n) for c in CONDITIONS}
        mis_f = {c: np.zeros(n) for c in CONDITIONS}
        matter = model.getMatterSubsystem()
        work = osim.State(state)
        # the shoulder coordinates (not the thorax's six, the elbow's or the forearm's, whose
        # actuators RMR leaves free) and the index of each coordinate's mobility in u
        sh = np.array([not (cn.startswith("ground_thorax") or cn in ("elbow_flexion", "pro_sup")) for cn in cnames])
        uidx = []
        for cn in cnames:
            for other in cnames:
                coords.get(other).setSpeedValue(work, 0.0)
            coords.get(cn).setSpeedValue(work, 1.0)
            uidx.append(int(np.argmax(np.abs(work.getU().to_numpy()))))
        uidx = np.array(uidx)
        for i in range(n):
            state.setTime(i / fs)
            for cn in cnames:
                co = coords.get(cn)
                co.setValue(state, float(q[cn][i]), False)
                co.setSpeedValue(state, float(u[cn][i]))
            model.realizeVelocity(state)
            model.equilibrateMuscles(state)
            fl = np.array([m.getActiveForceLengthMultiplier(state) for m in mus])
            fv = np.array([m.getForceVelocityMultiplier(state) for m in mus])
            fp = np.array([m.getPassiveForceMultiplier(state) for m in mus])
            cp = np.array([m.getCosPennationAngle(state) for m in mus])
            act_all[i] = fl * fv * F0 * cp
            pas_all[i] = fp * F0 * cp
            fv_all[i] = fv
            tgt = np.array([udot[cn][i] for cn in cnames])
            for c in CONDITIONS:
                x = np.concatenate([act_all[i] * rmr[c].activations[i] + pas_all[i], rmr[c].controls[i] * opt])
                for kk, s in enumerate(sacts):
                    s.setOverrideActuation(state, float(x[kk]))
                model.realizeAcceleration(state)
                gh[c][i] = glen.calcReactionOnParentExpressedInGround(state).get(1).to_numpy()
                ud = np.array([coords.get(cn).getAccelerationValue(state) for cn in cnames])
                mis[c][i] = float(np.max(np.abs(ud - tgt)[sh]))
                # the same mismatch as a generalized force, M (udot - target): small where a coordinate
                # is nearly degenerate (plane of elevation and axial rotation with the arm down)
                for j, cn in enumerate(cnames):
                    coords.get(cn).setSpeedValue(work, float(ud[j] - tgt[j]))
                tau = osim.Vector(state.getNU(), 0.0)
                matter.multiplyByM(state, work.getU(), tau)
                mis_f[c][i] = float(np.max(np.abs(tau.to_numpy()[uidx[sh]])))
        for j, m in enumerate(names):
            cols[f"active.{m}"] = act_all[:, j]
        for j, m in enumerate(names):
            cols[f"passive.{m}"] = pas_all[:, j]
        for j, m in enumerate(names):
            cols[f"fv.{m}"] = fv_all[:, j]
        for c in CONDITIONS:
            for a, ax in enumerate("xyz"):
                cols[f"gh.{c}.{ax}"] = gh[c][:, a]
            cols[f"gh.{c}.magnitude"] = np.linalg.norm(gh[c], axis=1)
            cols[f"accel_mismatch.{c}"] = mis[c]
            cols[f"accel_mismatch_generalized_force.{c}"] = mis_f[c]
        out = out_dir / f"{trial}_rmr_replay.csv.gz"
        pd.DataFrame(cols).to_csv(out, index=False, float_format="%.6g",
                                  compression={"method": "gzip", "mtime": 0})
        written.append(out)
        prov["trials"][trial] = dict(model=str(pathlib.Path(models[trial]).resolve().relative_to(ROOT)),
                                     model_sha256=sha(models[trial]), ik=str(ik.resolve().relative_to(ROOT)),
                                     ik_sha256=sha(ik), frames=n,
                                     rmr={c: dict(file=str(pathlib.Path(rmr[c].path).resolve().relative_to(ROOT)),
                                                  sha256=sha(rmr[c].path)) for c in CONDITIONS},
                                     output_sha256=sha(out), seconds=round(time.perf_counter() - t0, 1))
        if progress:
            progress(f"{trial}: {n} frames, {time.perf_counter() - t0:.1f} s -> {out}")
    (out_dir / "provenance.json").write_text(json.dumps(prov, indent=1) + "\n")
    return written


# --------------------------------------------------------------------------- the study
def _resolve(problem: dict, rel: str) -> pathlib.Path:
    base = pathlib.Path(problem.get("problem", {}).get("path", "problems/x.toml")).resolve().parent
    p = pathlib.Path(rel)
    return p if p.is_absolute() else (base / p).resolve()


def _ok(table) -> np.ndarray:
    return table["status"].isin(SOLVED).to_numpy()


def _take(arr, idx):
    """Rows ``idx`` of ``arr``; NaN where ``idx`` is -1."""
    arr = np.asarray(arr, float)
    out = np.full((len(idx),) + arr.shape[1:], np.nan)
    ok = idx >= 0
    out[ok] = arr[idx[ok]]
    return out


def run(problem: dict, outdir: pathlib.Path) -> dict[str, float]:
    """Run the peers study (see the module docstring) and write its report.

    Parameters
    ----------
    problem : dict
        A loaded problem file (:func:`musclefit.problems.load_problem`).
    outdir : pathlib.Path
        Where ``<TRIAL>_results.csv`` (musclefit), ``<TRIAL>_group_forces.csv``,
        ``comparison.csv``, ``<TRIAL>_peers.png`` and ``report.md`` are written.
    """
    import pandas as pd

    import musclefit
    from ..motion import read_motion

    outdir = pathlib.Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    src = problem.get("problem", {}).get("path", "seth2019_peers")
    ik_dir = _resolve(problem, param(problem, "ik_dir", "../datasets/sources/seth2019/ik", str))
    os_dir = _resolve(problem, param(problem, "opensim_dir", "../benchmarks/results/seth_opensim_so", str))
    rmr_dir = _resolve(problem, param(problem, "rmr_dir", "../datasets/sources/rmr2023", str))
    derived_dir = _resolve(problem, param(problem, "rmr_derived_dir", "../datasets/sources/rmr2023/derived", str))
    step = param(problem, "frame_step", 1, int)
    if step < 1:
        raise MusclefitError(f"{src}: [parameters] frame_step = {step}: give an integer >= 1")
    criterion = param(problem, "criterion", "activation2", str)
    backend = param(problem, "backend", "auto", str)
    gh_constraint = param(problem, "gh_constraint", True, bool)
    groups_param = param(problem, "groups", None, dict)
    trials = param(problem, "trials", None, list)
    timing = param(problem, "rmr_timing", None, dict)
    cmc_timing = param(problem, "cmc_timing", "CMC_Timings_allRun_3Hz_2022.txt", str)
    if not trials or not all(isinstance(t, dict) and isinstance(t.get("trial"), str) and isinstance(t.get("model"), str)
                             for t in trials):
        raise MusclefitError(f"{src}: [[parameters.trials]] entries need trial = \"...\" and model = \"...\"")
    cmc = read_cmc_timings(rmr_dir / cmc_timing) if (rmr_dir / cmc_timing).is_file() else {}

    vals: dict[str, float] = {}
    runs = []
    models: dict[str, object] = {}
    comp_rows = []
    for spec in trials:
        trial = spec["trial"]
        mpath = _resolve(problem, spec["model"])
        if str(mpath) not in models:
            models[str(mpath)] = musclefit.load_model(mpath)
        model = models[str(mpath)]
        names = list(model.element_names)
        k = len(names)
        groups = group_elements(model.groups, groups_param, src)
        # --- musclefit
        motion_all = read_motion(ik_dir / f"{trial}.mot", model=mpath)
        motion = motion_all[::step]
        t0 = time.perf_counter()
        res = musclefit.solve_motion(model, motion, criterion=criterion, backend=backend, gh_constraint=gh_constraint)
        mf_s = time.perf_counter() - t0
        res.to_csv(outdir / f"{trial}_results.csv")
        tab = res.table
        # the same without the GH cone: only to show what the cone does (not one of the peers)
        res_nc = musclefit.solve_motion(model, motion, criterion=criterion, backend=backend, gh_constraint=False)
        ok_nc = _ok(res_nc.table)
        times = tab["time"].to_numpy(float)
        ok_mf = _ok(tab)
        F = {"mf": np.where(ok_mf[:, None], tab[[f"force.{e}" for e in names]].to_numpy(float), np.nan)}
        gh = {"mf": np.where(ok_mf, tab["gh.magnitude"].to_numpy(float), np.nan)}
        F["mf_nocone"] = np.where(ok_nc[:, None], res_nc.table[[f"force.{e}" for e in names]].to_numpy(float), np.nan)
        gh["mf_nocone"] = np.where(ok_nc, res_nc.table["gh.magnitude"].to_numpy(float), np.nan)
        # --- OpenSim
        qs, dy = read_opensim_so(os_dir / f"{trial}.csv.gz")
        info_path = os_dir / f"{trial}.json"
        info = json.loads(info_path.read_text()) if info_path.is_file() else {}
        if info.get("model") and (ROOT / info["model"]).resolve() != mpath.resolve():
            raise MusclefitError(f"{src}: trial {trial}: OpenSim ran {info['model']}, the study uses {mpath}")
        i_os = align_times(times, qs["time"].to_numpy(float))
        ok_os = np.zeros(len(times), bool)
        ok_os[i_os >= 0] = qs["solved"].to_numpy(bool)[i_os[i_os >= 0]]
        F["os"] = np.where(ok_os[:, None], _take(qs[[f"force.{e}" for e in names]].to_numpy(float), i_os), np.nan)
        gh["os"] = np.where(ok_os, _take(qs["gh.magnitude"].to_numpy(float), i_os), np.nan)
        cap_os = _take(qs[[f"capacity.{e}" for e in names]].to_numpy(float), i_os)
        act_os = _take(qs[[f"activation.{e}" for e in names]].to_numpy(float), i_os)
        # --- RMR
        rep_path = derived_dir / f"{trial}_rmr_replay.csv.gz"
        if not rep_path.is_file():
            raise MusclefitError(f"{src}: {rep_path} is missing: it is written by `python -m musclefit.studies.peers "
                                 "derive-rmr` (needs opensim); see datasets/sources/rmr2023/README.md")
        rep = pd.read_csv(rep_path)
        rmr = {c: read_rmr(rmr_dir / c / RMR_FILE.format(trial=trial), k) for c in CONDITIONS}
        for c, r in rmr.items():
            if r.muscles and tuple(r.muscles) != tuple(names):
                raise MusclefitError(f"{r.path}: muscle order {r.muscles[:3]}... differs from the model's {names[:3]}...")
            if r.n != motion_all.n_frames or len(rep) != r.n:
                raise MusclefitError(f"{r.path}: {r.n} rows; the IK file has {motion_all.n_frames}, the replay {len(rep)}")
        t_rmr = float(motion_all.time[0]) + np.arange(rmr["withGH"].n) / rmr["withGH"].frequency
        i_rmr = align_times(times, t_rmr)
        active = _take(rep[[f"active.{e}" for e in names]].to_numpy(float), i_rmr)
        passive = _take(rep[[f"passive.{e}" for e in names]].to_numpy(float), i_rmr)
        fv = rep[[f"fv.{e}" for e in names]].to_numpy(float)
        acts = osim_actuators(mpath)
        coord_acts = [a for a in acts if a["kind"] == "CoordinateActuator"]
        shoulder = np.array([not (a["coordinate"].startswith("ground_thorax") or a["coordinate"] in
                                  ("elbow_flexion", "pro_sup")) for a in coord_acts])
        opt = np.array([a["optimal_force"] for a in coord_acts])
        for c in CONDITIONS:
            p = PEER_OF_CONDITION[c]
            a = _take(rmr[c].activations, i_rmr)
            F[p] = a * active + passive
            F[f"{p}_active"] = a * active
            gh[p] = _take(rep[f"gh.{c}.magnitude"].to_numpy(float), i_rmr)
            mis = rep[f"accel_mismatch.{c}"].to_numpy(float)
            vals[f"{trial}_{c}_replay_accel_mismatch_median"] = float(np.median(mis))
            vals[f"{trial}_{c}_replay_accel_mismatch_max"] = float(np.max(mis))
            misf = rep[f"accel_mismatch_generalized_force.{c}"].to_numpy(float)
            vals[f"{trial}_{c}_replay_mismatch_force_median_Nm"] = float(np.median(misf))
            vals[f"{trial}_{c}_replay_mismatch_force_max_Nm"] = float(np.max(misf))
            ctrl = rmr[c].controls[:, shoulder] * opt[shoulder] if len(coord_acts) == rmr[c].controls.shape[1] else \
                np.full((1, 1), np.nan)
            vals[f"{trial}_{c}_max_shoulder_reserve_Nm"] = float(np.nanmax(np.abs(ctrl)))
        vals[f"{trial}_rmr_fv_min"] = float(fv.min())
        vals[f"{trial}_rmr_fv_max"] = float(fv.max())
        # --- GH force from forces, by least squares on musclefit's equations
        q_r, _, _ = rmr_coordinates(motion_all.coordinates, rmr["withGH"].frequency)
        q_r = {kk: v[::step] for kk, v in q_r.items()}
        fr_rmr = _frames_from_coordinates(model, q_r, times, f"{trial} (RMR's 3 Hz coordinates)")
        from .. import statics

        ls = {}
        asm_r = statics.assemble(model, fr_rmr)
        for c in CONDITIONS:
            p = PEER_OF_CONDITION[c]
            ls[p] = gh_from_forces(model, fr_rmr, F[p], asm_r)
            ls[f"{p}_active"] = gh_from_forces(model, fr_rmr, F[f"{p}_active"], asm_r)
        del asm_r
        q_os = {col[2:]: _take(qs[col].to_numpy(float), i_os) for col in qs.columns if col.startswith("q.")}
        have = np.all(np.isfinite(np.column_stack(list(q_os.values()))), axis=1)
        q_os = {kk: np.where(have, v, np.nan) for kk, v in q_os.items()}
        fill = {kk: np.where(have, v, np.nanmean(v)) for kk, v in q_os.items()}  # rows without OpenSim: any posture, masked
        fr_os = _frames_from_coordinates(model, fill, times, f"{trial} (OpenSim's coordinates)")
        ls["os"] = gh_from_forces(model, fr_os, F["os"])
        for p in ("rmrgh", "rmrnogh", "os", "rmrgh_active", "rmrnogh_active"):
            g_ls = np.where(np.isfinite(F[p]).all(axis=1), ls[p]["gh_magnitude"], np.nan)
            ls[p]["gh_magnitude"] = g_ls
            vals[f"{trial}_gh_peak_{p}_ls_N"] = float(np.nanmax(g_ls))
            if p.endswith("_active"):
                continue
            vals[f"{trial}_{p}_ls_vs_own_gh_rms_N"] = pair_stats(g_ls, gh[p])["rms"]
            rf = ls[p]["residual_force"][np.isfinite(g_ls)]
            rm = ls[p]["residual_moment"][np.isfinite(g_ls)]
            vals[f"{trial}_{p}_ls_residual_force_median_N"] = float(np.median(rf))
            vals[f"{trial}_{p}_ls_residual_force_max_N"] = float(np.max(rf))
            vals[f"{trial}_{p}_ls_residual_moment_median_Nm"] = float(np.median(rm))
            vals[f"{trial}_{p}_ls_residual_moment_max_Nm"] = float(np.max(rm))
        # strengths: musclefit's (De Groote, true pennation) against OpenSim's at OpenSim's coordinates
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.abs(ls["os"]["strength"] / cap_os - 1.0)
        ratio = ratio[ok_os[:, None].repeat(k, 1) & (cap_os > 1.0)]
        vals[f"{trial}_strength_ratio_median"] = float(np.median(ratio))
        vals[f"{trial}_strength_ratio_p90"] = float(np.percentile(ratio, 90))
        floor = np.nansum(0.01 * cap_os, axis=1)
        vals[f"{trial}_os_floor_force_mean_N"] = float(np.mean(floor[ok_os]))
        vals[f"{trial}_os_at_floor_fraction"] = float(np.mean(act_os[ok_os] <= 0.0101))
        # --- the numbers
        both = ok_mf & ok_os
        vals[f"{trial}_frames"] = float(len(times))
        vals[f"{trial}_mf_solved"] = float(ok_mf.sum())
        vals[f"{trial}_os_solved"] = float(ok_os.sum())
        vals[f"{trial}_compared"] = float(both.sum())
        G = {p: group_sums(F[p], names, groups) for p in PEERS + AUX}
        Gp = group_sums(passive, names, groups)
        for g in list(groups) + ["all"]:
            for p in PEERS + AUX:
                vals[f"{trial}_{g}_mean_{p}_N"] = float(np.nanmean(np.where(both, G[p][g], np.nan)))
            vals[f"{trial}_{g}_rmr_passive_mean_N"] = float(np.nanmean(np.where(both, Gp[g], np.nan)))
            for a_, b_ in PAIRS + AUX_PAIRS:
                s = pair_stats(G[a_][g], G[b_][g], both)
                vals[f"{trial}_{g}_{a_}_{b_}_rms_N"] = s["rms"]
                vals[f"{trial}_{g}_{a_}_{b_}_r"] = s["r"]
                vals[f"{trial}_{g}_{a_}_{b_}_mean_diff_N"] = s["mean_diff"]
                comp_rows.append(dict(trial=trial, group=g, first=a_, second=b_, frames=s["n"], rms_N=s["rms"],
                                      r=s["r"], mean_diff_N=s["mean_diff"],
                                      mean_first_N=vals[f"{trial}_{g}_mean_{a_}_N"],
                                      mean_second_N=vals[f"{trial}_{g}_mean_{b_}_N"]))
        for p in PEERS + ("mf_nocone",):
            vals[f"{trial}_gh_peak_{p}_N"] = float(np.nanmax(np.where(both, gh[p], np.nan)))
            vals[f"{trial}_gh_mean_{p}_N"] = float(np.nanmean(np.where(both, gh[p], np.nan)))
        for p in ("rmrgh_active", "rmrnogh_active"):
            vals[f"{trial}_gh_mean_{p}_ls_N"] = float(np.nanmean(np.where(both, ls[p]["gh_magnitude"], np.nan)))
        vals[f"{trial}_mf_nocone_solved"] = float(ok_nc.sum())
        # where RMR's GH constraint acts: arm low against arm raised (musclefit's humerothoracic elevation)
        elev = np.rad2deg(tab["humerus.elevation"].to_numpy(float))
        d_rc = G["rmrgh"]["rotator_cuff"] - G["rmrnogh"]["rotator_cuff"] if "rotator_cuff" in groups else None
        for tag, sel in (("below_30", elev < 30.0), ("above_60", elev > 60.0)):
            if d_rc is not None and (sel & both).any():
                vals[f"{trial}_rotator_cuff_rmr_gh_effect_{tag}_N"] = float(np.mean(d_rc[sel & both]))
            if (sel & both).any():
                vals[f"{trial}_all_rmr_passive_{tag}_N"] = float(np.mean(Gp["all"][sel & both]))
        for a_, b_ in PAIRS:
            s = pair_stats(gh[a_], gh[b_], both)
            vals[f"{trial}_gh_{a_}_{b_}_rms_N"] = s["rms"]
            vals[f"{trial}_gh_{a_}_{b_}_r"] = s["r"]
            comp_rows.append(dict(trial=trial, group="gh_force", first=a_, second=b_, frames=s["n"], rms_N=s["rms"],
                                  r=s["r"], mean_diff_N=s["mean_diff"], mean_first_N=vals[f"{trial}_gh_mean_{a_}_N"],
                                  mean_second_N=vals[f"{trial}_gh_mean_{b_}_N"]))
        okd = dy["solved"].to_numpy(bool)
        vals[f"{trial}_os_dynamic_gh_peak_N"] = float(dy["gh.magnitude"].to_numpy(float)[okd].max()) if okd.any() \
            else float("nan")
        # --- time per frame
        vals[f"{trial}_mf_ms_per_frame"] = 1e3 * mf_s / len(times)
        steady = info.get("summary", {}).get("quasistatic", {}).get("steady_time_per_frame_s")
        vals[f"{trial}_os_ms_per_frame"] = 1e3 * float(steady) if steady is not None else float("nan")
        for c in CONDITIONS:
            f = (timing or {}).get(c)
            if f:
                vals[f"{trial}_{PEER_OF_CONDITION[c]}_ms_per_frame"] = 1e3 * read_rmr_timing(rmr_dir / f, trial) / \
                    rmr[c].n
        if trial in cmc:
            vals[f"{trial}_cmc_ms_per_frame"] = 1e3 * cmc[trial][0] / motion_all.n_frames
        # --- per-frame table
        cols = {"time": times, "musclefit_solved": ok_mf.astype(int), "opensim_solved": ok_os.astype(int)}
        for g in list(groups) + ["all"]:
            for p in PEERS + AUX:
                cols[f"{g}.{p}"] = G[p][g]
            cols[f"{g}.rmr_passive"] = Gp[g]
        for p in PEERS + ("mf_nocone",):
            cols[f"gh.{p}"] = gh[p]
        for p in ("rmrgh", "rmrnogh", "os", "rmrgh_active", "rmrnogh_active"):
            cols[f"gh.{p}_ls"] = ls[p]["gh_magnitude"]
            cols[f"ls_residual_force.{p}"] = ls[p]["residual_force"]
            cols[f"ls_residual_moment.{p}"] = ls[p]["residual_moment"]
        pd.DataFrame(cols).to_csv(outdir / f"{trial}_group_forces.csv", index=False, float_format="%.6g")
        low = both & (elev < 30.0)
        pas_low = np.nanmean(passive[low], axis=0) if low.any() else np.zeros(k)
        top = [(names[j], float(pas_low[j])) for j in np.argsort(-pas_low)[:3]]
        runs.append(dict(trial=trial, model=mpath, passive_top_low=top, times=times, G=G, Gp=Gp, gh=gh, ls=ls,
                         both=both, groups=groups,
                         elev=elev, step=step, n_all=motion_all.n_frames,
                         load=2.0 if "2kg" in mpath.name.lower() else 0.0))
    pd.DataFrame(comp_rows).to_csv(outdir / "comparison.csv", index=False, float_format="%.6g")
    figs = [_figure(outdir, r) for r in runs]
    _report(outdir, problem, runs, vals, figs, step, criterion, gh_constraint, timing, cmc_timing)
    return vals


# --------------------------------------------------------------------------- figure and report
STYLE = {"mf": dict(color="C0", lw=1.6, ls="-"), "os": dict(color="C1", lw=1.4, ls="-"),
         "rmrgh": dict(color="C2", lw=1.4, ls="-"), "rmrnogh": dict(color="C3", lw=1.2, ls="--")}


def _label(g: str) -> str:
    return {"all": "all 33 muscles", "gh_force": "GH force"}.get(g, g.replace("_", " "))


def _figure(outdir: pathlib.Path, r: dict) -> str:
    pyplot = plt()
    gl = list(r["groups"]) + ["all"]
    n = len(gl) + 1
    ncol = 4
    nrow = int(math.ceil(n / ncol))
    fig, axs = pyplot.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.9 * nrow), sharex=True)
    axs = axs.ravel()
    t = r["times"]
    m = r["both"]
    for ax, g in zip(axs, gl):
        for p in PEERS:
            ax.plot(t, np.where(m, r["G"][p][g], np.nan), label=PEER_LABEL[p], **STYLE[p])
        ax.plot(t, np.where(m, r["Gp"][g], np.nan), color="0.5", lw=1.0, ls=":", label="RMR passive part (both)")
        ax.set_title(_label(g), fontsize=10)
        ax.set_ylabel("force (N)")
        ax.grid(alpha=0.3)
    ax = axs[len(gl)]
    for p in PEERS:
        ax.plot(t, np.where(m, r["gh"][p], np.nan), label=PEER_LABEL[p], **STYLE[p])
    for p, c in (("rmrgh", "C2"), ("rmrnogh", "C3")):
        ax.plot(t, np.where(m, r["ls"][p]["gh_magnitude"], np.nan), color=c, lw=0.8, ls="-.",
                label=f"{PEER_LABEL[p]}, GH by least squares on musclefit's equations")
    ax.set_title("|GH force|", fontsize=10)
    ax.set_ylabel("force (N)")
    ax.grid(alpha=0.3)
    for a in axs[len(gl) + 1:]:
        a.axis("off")
    for a in axs[-ncol:]:
        a.set_xlabel("time (s)")
    h, lab = axs[len(gl)].get_legend_handles_labels()
    h0, lab0 = axs[0].get_legend_handles_labels()
    h += [h0[-1]]
    lab += [lab0[-1]]
    fig.legend(h, lab, loc="lower center", fontsize=8, ncol=4, frameon=False, bbox_to_anchor=(0.5, 0.0))
    load = f"{r['load']:g} kg"
    fig.suptitle(f"{r['trial']} ({load} in the hand): group forces of the three peers on the same Seth 2019 model "
                 f"({_every(r['step'])}; frames both musclefit and OpenSim solved)", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    name = f"{r['trial']}_peers.png"
    fig.savefig(outdir / name, dpi=90)
    pyplot.close(fig)
    return name


def _f(v, fmt=".0f") -> str:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "-"
    out = format(v, fmt)
    return out[1:] if out.startswith("-") and float(out) == 0 else out  # no "-0"


def _every(step: int) -> str:
    return "every frame" if step == 1 else f"every {step}th frame"


def _report(outdir, problem, runs, vals, figs, step, criterion, gh_constraint, timing, cmc_timing):
    g = lambda k: vals.get(k, float("nan"))  # noqa: E731
    lab = {**PEER_LABEL, **AUX_LABEL}
    pairs_h = " | ".join(f"{lab[a]} - {lab[b]}" for a, b in PAIRS + AUX_PAIRS)
    tm = [r["trial"] for r in runs]
    L = ["## What this is", "",
         "The same subject, model and trials through three muscle-redundancy solvers: musclefit, OpenSim 4.6's "
         "StaticOptimization (run here) and the published results of the rapid muscle redundancy (RMR) solver "
         "(Belli et al. 2023), with and without its glenohumeral (GH) stability constraint. The result is the "
         "difference between them, with its sign; nothing passes or fails. **No parameter of musclefit was tuned to "
         "match anyone**: the model is the `.osim` file as it is, solved with musclefit's defaults "
         f"(criterion {criterion}, activation in [0, 1], no passive force, GH cone "
         f"{'on' if gh_constraint else 'off'}).", "",
         "## The peers and how each number was obtained", "",
         f"- **musclefit**: `musclefit.load_model(<.osim>)`, `solve_motion(model, read_motion(<TRIAL>.mot)"
         f"{'' if step == 1 else f'[::{step}]'})` ({_every(step)}), static, the IK coordinates as they are (no "
         "filter), the thorax orientation of each frame turning gravity; the 2 kg trials with the 2 kg model (the "
         "load is in the hand body's mass). The same run without the GH cone is shown only to explain the "
         "differences (`musclefit without the GH cone`).",
         "- **OpenSim SO**: `benchmarks/results/seth_opensim_so/<TRIAL>.csv.gz`, mode `quasistatic` (velocities 0, "
         "force-velocity 1): sum of squared activations over the muscles (and reserves that stay near zero), "
         "activation in [0.01, 1] (Millard's minimum activation), active force only, coordinates low-passed at 6 Hz "
         "and assembled, no GH constraint. Frames OpenSim flags `solved = 0` are left out.",
         "- **RMR**: the published activations (`datasets/sources/rmr2023/`, copies), solved by RMR with "
         "accelerations (inertia), activation in [0, 1] with bounds that follow the previous frame (first-order "
         "activation dynamics) and, in `with GH`, its own constraint keeping the GH force within a cone towards the "
         "glenoid centre (the settings of the repository's `main_analyse_dataset.m` at that commit). RMR's muscle "
         "force is `a F0 fL fV cos(phi) + F0 fP cos(phi)` at its own state (3 Hz "
         "low-passed IK coordinates, speeds by finite differences, rigid tendon, Millard's curves; rmr-solver "
         "`RMR_analysis.m`): **with force-velocity and with the passive force**, which neither musclefit nor "
         "OpenSim's SO count. The multipliers were computed once with OpenSim 4.6 at that state "
         "(`datasets/sources/rmr2023/derived/`, `python -m musclefit.studies.peers derive-rmr`); the same replay "
         "gives RMR's GH force as RMR computes it (the GH joint's reaction, with inertia). Check of the rebuilt "
         "state: on the 9 shoulder coordinates the replay meets RMR's target accelerations to a median of "
         + ", ".join(f"{t} {_f(g(t + '_withGH_replay_accel_mismatch_median'), '.1f')}" for t in tm) +
         " rad/s^2 (with GH), largest with the arm hanging, where the plane of elevation and the axial rotation "
         "are nearly degenerate; as a generalized force (mass matrix times the mismatch) that is a median of "
         + ", ".join(f"{_f(g(t + '_withGH_replay_mismatch_force_median_Nm'), '.2f')}" for t in tm) +
         " N m (largest " + ", ".join(f"{_f(g(t + '_withGH_replay_mismatch_force_max_Nm'), '.1f')}" for t in tm) +
         "), the same with and without GH, so it comes from the state rebuilt here (the targets), not from RMR's "
         "solution. Shifting RMR's rows by one frame, or leaving out the passive force, makes the mismatch tens to "
         "hundreds of rad/s^2. RMR's shoulder coordinate actuators stay below "
         + _f(max(g(t + f'_{c}_max_shoulder_reserve_Nm') for t in tm for c in CONDITIONS), '.3f') + " N m.",
         "- **Frames** are matched by time: the IK file's, OpenSim's `time` column, RMR's row i = IK row i "
         "(100 Hz). Only frames both musclefit and OpenSim solved are compared.",
         "- **GH force by least squares.** RMR stores no GH force; besides the replay, it is computed from RMR's "
         "muscle forces with musclefit's equations at RMR's posture: with the 33 forces fixed, the 18 equilibrium "
         "equations of clavicle, scapula and arm are solved for the 12 reactions (SC 4, scapulothoracic 2, AC 3, "
         "GH 3) by unweighted least squares. The residual is what static equilibrium with these forces cannot "
         "balance (RMR's inertia terms and coordinate actuators, and any difference in the two codes' reading of "
         "the model). The same least squares on OpenSim's quasi-static forces at OpenSim's coordinates, which are "
         "statically consistent, calibrates the method.", "",
         "## Group forces", "",
         "Mean over the compared frames of each peer's group force (N), and per pair: RMS difference of the group "
         "force over time, N, (Pearson r). The last two columns compare with RMR's force less its passive part "
         "(what an activation-only solver like musclefit or OpenSim's SO counts), and musclefit without its cone "
         "with RMR without its constraint. Groups are musclefit's groups of the Seth model (`[parameters.groups]`).",
         ""]
    for r in runs:
        T = r["trial"]
        L += [f"### {T} ({r['load']:g} kg; {int(g(T + '_compared'))} frames compared of {int(g(T + '_frames'))}, "
              f"{_every(step)} of {r['n_all']})", "",
              "| group | musclefit | OpenSim SO | RMR with GH | RMR without GH | of which RMR passive | " + pairs_h + " |",
              "|---|---|---|---|---|---|" + "---|" * len(PAIRS + AUX_PAIRS)]
        for grp in list(r["groups"]) + ["all"]:
            cells = [_f(g(f"{T}_{grp}_mean_{p}_N")) for p in PEERS] + [_f(g(f"{T}_{grp}_rmr_passive_mean_N"))]
            cells += [f"{_f(g(f'{T}_{grp}_{a}_{b}_rms_N'))} ({_f(g(f'{T}_{grp}_{a}_{b}_r'), '.2f')})"
                      for a, b in PAIRS + AUX_PAIRS]
            L.append(f"| {_label(grp)} | " + " | ".join(cells) + " |")
        L.append("")
    L += ["## GH force", "",
          "Peak / mean |GH| over the compared frames (N). RMR's from the replay; by least squares (LS) on "
          "musclefit's equations: its peak, (its RMS difference from the replay), and its residual, median / "
          "largest over the frames, force rows N; moment rows N m. The same LS on OpenSim's forces against "
          "OpenSim's own GH; OpenSim's dynamic mode (with inertia) for context; and RMR's mean |GH| by LS without "
          "its passive forces.", "",
          "| trial | musclefit | musclefit without the GH cone | OpenSim SO | RMR with GH | RMR without GH | "
          "RMR with GH by LS | RMR without GH by LS | LS residual, RMR with GH | OpenSim by LS (LS - own RMS); "
          "residual | OpenSim dynamic mode, peak | RMR with GH / without GH, mean, active part only (LS) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        T = r["trial"]
        pm = [f"{_f(g(f'{T}_gh_peak_{p}_N'))} / {_f(g(f'{T}_gh_mean_{p}_N'))}"
              for p in ("mf", "mf_nocone", "os", "rmrgh", "rmrnogh")]
        lsc = [f"{_f(g(f'{T}_gh_peak_{p}_ls_N'))} ({_f(g(f'{T}_{p}_ls_vs_own_gh_rms_N'))})" for p in ("rmrgh", "rmrnogh")]
        resid = (f"{_f(g(f'{T}_rmrgh_ls_residual_force_median_N'), '.1f')} / "
                 f"{_f(g(f'{T}_rmrgh_ls_residual_force_max_N'), '.1f')}; "
                 f"{_f(g(f'{T}_rmrgh_ls_residual_moment_median_Nm'), '.2f')} / "
                 f"{_f(g(f'{T}_rmrgh_ls_residual_moment_max_Nm'), '.2f')}")
        osls = (f"{_f(g(f'{T}_gh_peak_os_ls_N'))} ({_f(g(f'{T}_os_ls_vs_own_gh_rms_N'), '.1f')}); "
                f"{_f(g(f'{T}_os_ls_residual_force_median_N'), '.2f')} / {_f(g(f'{T}_os_ls_residual_force_max_N'), '.2f')}; "
                f"{_f(g(f'{T}_os_ls_residual_moment_median_Nm'), '.3f')} / "
                f"{_f(g(f'{T}_os_ls_residual_moment_max_Nm'), '.3f')}")
        act = f"{_f(g(f'{T}_gh_mean_rmrgh_active_ls_N'))} / {_f(g(f'{T}_gh_mean_rmrnogh_active_ls_N'))}"
        L.append(f"| {T} | " + " | ".join(pm + lsc + [resid, osls, _f(g(f'{T}_os_dynamic_gh_peak_N')), act]) + " |")
    L += ["", "RMS difference (r) of |GH| over time:", "", "| trial | " +
          " | ".join(f"{PEER_LABEL[a]} - {PEER_LABEL[b]}" for a, b in PAIRS) + " |", "|---|" + "---|" * len(PAIRS)]
    for r in runs:
        T = r["trial"]
        L.append(f"| {T} | " + " | ".join(f"{_f(g(f'{T}_gh_{a}_{b}_rms_N'))} ({_f(g(f'{T}_gh_{a}_{b}_r'), '.2f')})"
                                         for a, b in PAIRS) + " |")
    L += ["", "## Time per frame", "",
          "ms per frame of motion. musclefit: measured in this run (building the frames, the geometry of the `.osim` "
          "model evaluated interpreted, and the solve; not reading the file or building the model). OpenSim SO: its "
          "steady time per frame from its own run here (`<TRIAL>.json`). RMR and CMC: **published** totals over the "
          "trial's frames, measured by the authors on another machine (RMR: `tOptim_*.mat`, trial order inferred, "
          "see the data README; CMC: `CMC_Timings_allRun_3Hz_2022.txt`); they compare with the first two only as "
          "far as the machines compare.", "",
          "| trial | musclefit (this run) | OpenSim SO (here) | RMR with GH (published) | RMR without GH (published) "
          "| CMC (published) |", "|---|---|---|---|---|---|"]
    for r in runs:
        T = r["trial"]
        L.append(f"| {T} | {_f(g(T + '_mf_ms_per_frame'), '.1f')} | {_f(g(T + '_os_ms_per_frame'))} | "
                 f"{_f(g(T + '_rmrgh_ms_per_frame'))} | {_f(g(T + '_rmrnogh_ms_per_frame'))} | "
                 f"{_f(g(T + '_cmc_ms_per_frame'))} |")
    L += ["", "## Where musclefit differs, and why", ""]
    L += _discussion(runs, vals)
    L += ["", "## CMC", "",
          "The RMR paper also ran computed muscle control (CMC) on these trials. Its muscle forces "
          "(`ThoracoscapularShoulderCMC_Actuation_force.sto`) and states (`..._states.sto`) for ABD01, ABD21, FLX01 "
          "and FLX21 are not in the stored copy of the repository used here (only kinematics, position errors and, "
          "for ABD21, FLX01 and FLX21, the excitations, which are not forces), so CMC is not compared on forces; "
          "only its published time is given above.", "",
          "## Data and licence", "",
          "RMR results: ComputationalBiomechanicsLab/rmr-solver, commit d40ebd8ba658633993e531e408c0d96df30ff367, "
          "`Results/` (data under CC BY 4.0, `LICENSE_data`: Belli, Joshi, Prendergast, Beck, Della Santina, Peternel, "
          "Seth 2023); copies and the derived replay in `datasets/sources/rmr2023/` (README there). Cite: Belli I, "
          "Joshi S, Prendergast JM, Beck I, Della Santina C, Peternel L, Seth A (2023) Does enforcing glenohumeral "
          "joint stability matter? A new rapid muscle redundancy solver highlights the importance of non-superficial "
          "shoulder muscles. PLoS ONE 18(11): e0295003.", "",
          "## Files", "",
          "`<TRIAL>_results.csv`: musclefit's results. `<TRIAL>_group_forces.csv`: the group forces of every peer per "
          "frame, RMR's passive part, the GH forces (own, and by least squares with the residual). `comparison.csv`: "
          "every pair, group and trial (RMS, r, mean difference). `<TRIAL>_peers.png`: the figures below.", ""]
    for f in figs:
        L += [f"![{f}]({f})", ""]
    write_report(outdir, problem, vals, L)


def _join(T, vals, fmt, key) -> str:
    return ", ".join(f"{t} {_f(vals.get(key.format(t=t), float('nan')), fmt)}" for t in T)


def _discussion(runs, vals) -> list[str]:
    """Sentences computed from this run's numbers (no fixed magnitudes)."""
    g = lambda k: vals.get(k, float("nan"))  # noqa: E731
    T = [r["trial"] for r in runs]
    out = []
    # --- OpenSim
    d_all = np.array([-g(f"{t}_all_mf_os_mean_diff_N") for t in T])
    floor = np.array([g(f"{t}_os_floor_force_mean_N") for t in T])
    gh_d = [g(f"{t}_gh_mean_os_N") - g(f"{t}_gh_mean_mf_N") for t in T]
    share = "most of" if np.all(floor >= 0.5 * d_all) else "part of"
    out.append("- **Against OpenSim's SO** the group forces follow each other in time (r of the summed force "
               + _join(T, vals, ".2f", "{t}_all_mf_os_r") + "), and musclefit's are lower: the summed muscle force by "
               + ", ".join(f"{t} {_f(d)}" for t, d in zip(T, d_all)) + " N on average, the mean |GH| by "
               + ", ".join(f"{t} {_f(d)}" for t, d in zip(T, gh_d)) + f" N. OpenSim's minimum activation of 0.01 is "
               f"{share} that: every muscle carries at least 1 % of its strength, which alone is "
               + ", ".join(f"{t} {_f(f)}" for t, f in zip(T, floor)) + " N of muscle force per frame ("
               + ", ".join(f"{100 * g(f'{t}_os_at_floor_fraction'):.0f} %" for t in T) + " of OpenSim's "
               "muscle-frames sit at that floor): co-contraction that compresses the joint and balances no moment. "
               "With OpenSim's bounds and strengths musclefit reproduces OpenSim's forces to about 1 N RMS "
               "(benchmarks/results/seth_same_model.md).")
    out.append("- **Muscle strength per frame.** musclefit's active force-length curve is De Groote et al. 2016's "
               "with the true pennation angle; OpenSim's and RMR's are Millard's (OpenSim's SO with a pennation quirk, "
               "seth_opensim_so/README.md). At OpenSim's coordinates the two strengths differ by a median of "
               + ", ".join(f"{100 * g(f'{t}_strength_ratio_median'):.0f} %" for t in T) + " (90th percentile "
               + ", ".join(f"{100 * g(f'{t}_strength_ratio_p90'):.0f} %" for t in T) + "), which shifts load between "
               "synergists under an activation criterion.")
    # --- RMR
    pas = [g(f"{t}_all_rmr_passive_mean_N") for t in T]
    fvmin = min(g(f"{t}_rmr_fv_min") for t in T)
    fvmax = max(g(f"{t}_rmr_fv_max") for t in T)
    r_rc = np.array([g(f"{t}_rotator_cuff_mf_rmrgh_r") for t in T])
    trend = "run in opposite directions over a raise" if np.all(r_rc < 0) else "follow each other poorly"
    tops = "; ".join(f"{r['trial']} " + ", ".join(f"{m} {_f(f)} N" for m, f in r["passive_top_low"]) for r in runs)
    out.append("- **Against RMR** the largest single difference is the passive force: RMR counts it, musclefit (by "
               "default) and OpenSim's SO do not. Summed over the muscles it is "
               + ", ".join(f"{t} {_f(p)}" for t, p in zip(T, pas)) + " N on average, of RMR's "
               + _join(T, vals, ".0f", "{t}_all_mean_rmrgh_N") + " N (with GH), "
               + _join(T, vals, ".0f", "{t}_all_rmr_passive_below_30_N") + " N below 30 deg of "
               "humerothoracic elevation and " + _join(T, vals, ".0f", "{t}_all_rmr_passive_above_60_N") + " N above "
               "60 deg (below 30 deg, the three largest: " + tops + "), so musclefit's "
               f"and RMR's rotator-cuff forces {trend} (r " + _join(T, vals, ".2f", "{t}_rotator_cuff_mf_rmrgh_r")
               + "). Less its passive part, RMR's summed force is " + _join(T, vals, ".0f", "{t}_all_mean_rmrgh_active_N")
               + " N against musclefit's " + _join(T, vals, ".0f", "{t}_all_mean_mf_N") + " N (r "
               + _join(T, vals, ".2f", "{t}_all_mf_rmrgh_active_r") + "); without either GH constraint as well, "
               "RMR's is " + _join(T, vals, ".0f", "{t}_all_mean_rmrnogh_active_N") + " N against "
               + _join(T, vals, ".0f", "{t}_all_mean_mf_nocone_N") + " N. What remains has causes this study does not "
               "separate: the strength curves (above), and RMR's dynamics: its force-velocity factor ranges "
               f"{fvmin:.2f} to {fvmax:.2f} over muscles and frames (musclefit and OpenSim's quasi-static SO use 1), "
               "it balances accelerations, works on 3 Hz filtered coordinates and bounds each activation by the "
               "previous frame's.")
    rc_r = [g(f"{t}_rotator_cuff_mean_rmrgh_N") - g(f"{t}_rotator_cuff_mean_rmrnogh_N") for t in T]
    rc_m = [g(f"{t}_rotator_cuff_mean_mf_N") - g(f"{t}_rotator_cuff_mean_mf_nocone_N") for t in T]
    gh_r = [g(f"{t}_gh_mean_rmrgh_N") - g(f"{t}_gh_mean_rmrnogh_N") for t in T]
    gh_m = [g(f"{t}_gh_mean_mf_N") - g(f"{t}_gh_mean_mf_nocone_N") for t in T]
    out.append("- **The GH constraint.** RMR's constraint raises its mean rotator-cuff force by "
               + ", ".join(f"{t} {_f(d, '+.0f')}" for t, d in zip(T, rc_r)) + " N and its mean |GH| by "
               + ", ".join(f"{_f(d, '+.0f')}" for d in gh_r) + " N; musclefit's cone (another shape, in the glenoid "
               "frame musclefit builds from the scapula's landmarks) changes musclefit's mean rotator-cuff force by "
               + ", ".join(f"{t} {_f(d, '+.0f')}" for t, d in zip(T, rc_m)) + " N and its mean |GH| by "
               + ", ".join(f"{_f(d, '+.0f')}" for d in gh_m) + " N. RMR's constraint acts most with the arm low: "
               "its rotator-cuff increase is " + _join(T, vals, "+.0f", "{t}_rotator_cuff_rmr_gh_effect_below_30_N")
               + " N on average below 30 deg of humerothoracic elevation and "
               + _join(T, vals, "+.0f", "{t}_rotator_cuff_rmr_gh_effect_above_60_N") + " N above 60 deg.")
    res_m = [g(f"{t}_rmrgh_ls_residual_moment_median_Nm") for t in T]
    lsd = np.array([g(f"{t}_rmrgh_ls_vs_own_gh_rms_N") for t in T])
    ghm = np.array([g(f"{t}_gh_mean_rmrgh_N") for t in T])
    verdict = ("recovers RMR's GH force closely: RMR's inertia terms are small in these slow trials"
               if np.all(lsd <= 0.02 * ghm) else "is only indicative for RMR's dynamic solution; the replay is RMR's")
    out.append("- **RMR's GH force from musclefit's equations.** With RMR's forces held fixed, static equilibrium "
               "leaves a residual of a median " + ", ".join(_f(x, ".2f") for x in res_m) + " N m in the moment rows "
               "(with OpenSim's statically consistent forces: " + _join(T, vals, ".2f", "{t}_os_ls_residual_moment_median_Nm")
               + " N m, musclefit's reading of the model against OpenSim's), and the least-squares |GH| differs from "
               "RMR's replayed one by " + ", ".join(_f(x, ".0f") for x in lsd) + f" N RMS: the static least squares "
               f"{verdict}. Without RMR's passive forces its mean |GH| would be "
               + _join(T, vals, ".0f", "{t}_gh_mean_rmrgh_active_ls_N") + " N instead of "
               + _join(T, vals, ".0f", "{t}_gh_mean_rmrgh_N") + " N (with GH).")
    pk = ", ".join(f"{t} {_f(g(f'{t}_gh_peak_mf_N'))} / {_f(g(f'{t}_gh_peak_os_N'))} / {_f(g(f'{t}_gh_peak_rmrgh_N'))} / "
                   f"{_f(g(f'{t}_gh_peak_rmrnogh_N'))}" for t in T)
    out.append(f"- Peak |GH| (musclefit / OpenSim / RMR with GH / RMR without GH, N): {pk}. OpenSim's dynamic mode "
               "(with inertia) peaks at " + _join(T, vals, ".0f", "{t}_os_dynamic_gh_peak_N") + " N.")
    return out


# --------------------------------------------------------------------------- command line
def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m musclefit.studies.peers",
                                 description="Maintainer tools of the peers study (issue 18, part 3).")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("derive-rmr", help="replay RMR's results with OpenSim 4.6 (needs opensim) and write "
                                          "datasets/sources/rmr2023/derived/")
    d.add_argument("--trials", nargs="+", default=["ABD01", "ABD21", "FLX01", "FLX21"])
    d.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    if a.cmd == "derive-rmr":
        derive_rmr_with_opensim(tuple(a.trials), out_dir=a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
