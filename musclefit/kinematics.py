"""From a motion to frames: the ISB mapping, the girdle, the dynamics, plausibility.

The ISB frames of the motion are mapped onto the model's bone frames through the model's
landmarks: with ``E_b`` the ISB axes of bone b expressed in the model's bone frame (built
from the model's landmarks at its reference posture, ISB definitions of Wu et al. 2005)
and ``Q_b`` the measured ISB orientation of bone b relative to the ISB thorax frame,
the model orientation is ``R_b = E_thorax Q_b E_b^T``.

:func:`motion_kinematics` is the entry point: a :class:`Kinematics` (the
:class:`~musclefit.statics.Frames`, the girdle source used, the IK fit when IK ran, and
each frame's plausibility flag). Nothing here solves anything.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import MotionDataError, MusclefitError, ProblemError
from .statics import Frames, make_frames

GIRDLE_SOURCES = ("measured", "rhythm", "song2018", "closed-chain", "ik")

# --------------------------------------------------------------------------- ISB mapping
def isb_axes(model) -> dict[str, np.ndarray]:
    """ISB axes of thorax, clavicle, scapula, humerus in the model's bone frames (3x3, columns).

    Built from the model's landmarks (IJ, PX, C7, T8; SC, AC; AA, TS, AI; GH, EL, EM) at
    the model's reference posture (the clavicle frame needs the thorax Y axis).
    """
    from .motion.frames import clavicle_frame, humerus_frame, scapula_frame, thorax_frame

    sp = model.spec
    q = model.reference_coordinates()
    R = dict(zip(("clavicle", "scapula", "humerus"), model.orientations(q)))
    R["thorax"] = np.eye(3)
    # the joint centres from the small frame_data function (the geometry function is most of
    # the model's cache file, and a run on the compiled geometry need not read it)
    o = np.array(model.functions["frame_data"](**model._posture_args(q))["centres"])
    org = {"thorax": np.zeros(3), "clavicle": o[:, 0], "scapula": o[:, 1], "humerus": o[:, 2]}

    def lm(name):  # landmark in the thorax frame at the reference posture
        bone, p = sp.landmarks[name]
        return org[bone] + R[bone] @ p

    T = thorax_frame(lm("IJ"), lm("PX"), lm("C7"), lm("T8")).rotation
    C = clavicle_frame(lm("SC"), lm("AC"), T[:, 1]).rotation
    S = scapula_frame(lm("AA"), lm("TS"), lm("AI")).rotation
    H = humerus_frame(lm("GH"), lm("EL"), lm("EM")).rotation
    # ISB axes in each bone's own frame: E_b = R_b^T (axes in thorax coordinates)
    return {"thorax": T, "clavicle": R["clavicle"].T @ C, "scapula": R["scapula"].T @ S,
            "humerus": R["humerus"].T @ H}


def model_rotations_from_isb(model, Q: dict[str, np.ndarray]) -> np.ndarray:
    """(N, 3, 3, 3) model bone rotations from ISB rotations ``Q[bone]`` (N, 3, 3)."""
    E = isb_axes(model)
    out = []
    for b in ("clavicle", "scapula", "humerus"):
        out.append(np.einsum("ij,njk,lk->nil", E["thorax"], Q[b], E[b]))
    return np.stack(out, axis=1)


def isb_from_model_rotations(model, R: np.ndarray) -> dict[str, np.ndarray]:
    """Inverse of :func:`model_rotations_from_isb`: ISB rotations (N, 3, 3) per bone."""
    E = isb_axes(model)
    out = {}
    for k, b in enumerate(("clavicle", "scapula", "humerus")):
        out[b] = np.einsum("ji,njk,kl->nil", E["thorax"], R[:, k], E[b])
    return out


# --------------------------------------------------------------------------- girdle
def fill_girdle(model, motion, girdle: str, first_frame: int = 0):
    """Motion with clavicle and scapula filled in when the girdle source asks for it.

    ``measured``: the file's clavicle and scapula (an error if it has none);
    ``rhythm`` (the default for a humerus-only motion): the in-vivo regression of de Groot &
    Brand (2001) from the humerus (:mod:`musclefit.girdle.degroot2001`), its scapula then put
    on the thorax ellipsoid: protraction and tilt solved so that TS and AI touch it, the
    clavicle and the upward rotation kept; ``song2018``: Song et al. (2018)'s rhythm (their
    Tables 5 to 7, chosen by the plane of elevation) as published, not projected;
    ``closed-chain``: Song 2018's clavicle and upward rotation, projected on the ellipsoid as
    ``rhythm`` is. The contact gaps of every source are in the results (``st.ts.gap``,
    ``st.ai.gap``). ``first_frame``: the number of the motion's first frame in the
    recording (for messages, when a long recording is taken a chunk at a time).
    """
    if girdle not in GIRDLE_SOURCES:
        raise ProblemError(f"girdle source {girdle!r} is not one of {', '.join(GIRDLE_SOURCES)}")
    if girdle == "measured":
        missing = [b for b in ("clavicle", "scapula", "humerus") if b not in motion.measured_bones]
        if missing:
            raise MotionDataError(f"{motion.source}: the motion has no {', '.join(missing)} columns, which the "
                                  f"'measured' girdle source needs; use --girdle rhythm or closed-chain")
        return motion
    if "humerus" not in motion.measured_bones:
        raise MotionDataError(f"{motion.source}: the motion has no humerus columns (humerus.y, humerus.x, "
                              "humerus.yy), which every girdle source needs")
    h = motion.humerus
    if girdle == "rhythm":
        from .girdle.degroot2001 import rhythm_series

        clav, scap = rhythm_series(h)
        return motion.with_bones(clavicle=clav, scapula=scapula_on_ellipsoid(model, clav, scap, motion.source,
                                                                                             first_frame=first_frame))
    from .girdle.song2018 import song2018_rhythm_series

    # ISB YXY: the second angle is negative for elevation; Song's rhythm takes it positive up
    series = song2018_rhythm_series(h[:, 0], -h[:, 1], clamp=True)
    clav = np.column_stack([series["clav_y"], series["clav_x"], series["clav_z"]])
    scap = np.column_stack([series["scap_y"], series["scap_x"], series["scap_z"]])
    if girdle == "closed-chain":
        scap = scapula_on_ellipsoid(model, clav, scap, motion.source, first_frame=first_frame)
    return motion.with_bones(clavicle=clav, scapula=scap)


def scapula_on_ellipsoid(model, clav: np.ndarray, scap: np.ndarray, source: str = "<motion>",
                         tol: float = 1e-9, max_iter: int = 30, first_frame: int = 0) -> np.ndarray:
    """Scapula protraction and tilt (ISB YXZ y and z) solved so that TS and AI lie on the
    thorax ellipsoid, the clavicle and the upward rotation (ISB x) kept.

    Two equations, ``sqrt(sum(((p - c) / r)^2)) - 1 = 0`` for p = TS, AI, in two unknowns a
    frame, solved for every frame at once by damped Newton steps (central-difference 2x2
    Jacobians), starting from the given angles.

    Raises
    ------
    ProblemError
        Naming the first frame for which no such pose exists (its gap).
    """
    from .motion.euler import compose

    sp = model.spec
    E = isb_axes(model)
    n = len(scap)
    Rc = np.einsum("ij,njk,lk->nil", E["thorax"], compose("YXZ", clav), E["clavicle"])
    o_ac = sp.joints["SC"].location + Rc @ sp.joints["AC"].location
    pts = np.stack(list(sp.contact_points.values()))  # (2, 3)

    def residual(yz):
        ang = np.column_stack([yz[:, 0], scap[:, 1], yz[:, 1]])
        Rs = np.einsum("ij,njk,lk->nil", E["thorax"], compose("YXZ", ang), E["scapula"])
        x = o_ac[:, None, :] + np.einsum("nij,pj->npi", Rs, pts)
        return np.sqrt(np.sum(((x - sp.ellipsoid_centre) / sp.ellipsoid_radii) ** 2, axis=-1)) - 1.0

    yz = scap[:, [0, 2]].astype(float).copy()
    h = 1e-6
    r = residual(yz)
    for _ in range(max_iter):
        if np.max(np.abs(r)) < tol:
            break
        J = np.empty((n, 2, 2))
        for k in range(2):
            d = np.zeros(2)
            d[k] = h
            J[:, :, k] = (residual(yz + d) - residual(yz - d)) / (2 * h)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        ok = np.abs(det) > 1e-12
        step = np.zeros((n, 2))
        step[ok] = np.linalg.solve(J[ok], -r[ok][..., None])[..., 0]
        step = np.clip(step, -0.2, 0.2)  # at most ~11 deg a step: stay on the branch near the start
        yz_new = yz + step
        r_new = residual(yz_new)
        worse = np.max(np.abs(r_new), axis=1) > np.max(np.abs(r), axis=1)
        yz_new[worse] = yz[worse] + 0.5 * step[worse]  # damp where the full step did not help
        yz = yz_new
        r = np.where(worse[:, None], residual(yz), r_new)
    gap = np.max(np.abs(r), axis=1)
    bad = np.flatnonzero(gap > 1e-6)
    if bad.size:
        i = int(bad[0])
        raise ProblemError(f"{source}: frame {i + first_frame}: no scapula pose puts TS and AI on the thorax ellipsoid "
                           f"(gap {gap[i]:.3g}); use --girdle song2018 (not projected)")
    out = scap.astype(float).copy()
    out[:, 0], out[:, 2] = yz[:, 0], yz[:, 1]
    return out


def contact_distances(model, R: np.ndarray) -> np.ndarray:
    """(N, 2) distances [m] of the TS and AI contact points from the thorax ellipsoid,
    positive outside, to first order: F(p) / |grad F(p)| with F = sum(((p-c)/r)^2) - 1.
    The points are the model's (its ``frame_data``)."""
    from .statics import Frames, frame_data

    sp = model.spec
    n = len(R)
    z = np.zeros(n)
    fd = frame_data(model, Frames(R=np.asarray(R, float), elbow=z, pronation=z, hand_load=z, gravity=np.zeros((n, 3))))
    x = np.swapaxes(fd["contact_points"], 1, 2)  # (N, m, 3)
    u = (x - sp.ellipsoid_centre) / sp.ellipsoid_radii
    F = np.sum(u * u, axis=2) - 1.0
    grad = 2.0 * u / sp.ellipsoid_radii
    return F / np.linalg.norm(grad, axis=2)


# --------------------------------------------------------------------------- frames
@dataclass(frozen=True)
class Kinematics:
    """A motion turned into frames (what the solver needs), and how.

    ``frames``: the :class:`~musclefit.statics.Frames`; ``girdle``: the girdle source used
    (``measured``, ``rhythm``, ..., ``ik`` or ``model coordinates``); ``ik``: the
    :class:`musclefit.ik.IKResult` when the girdle came from landmark IK, else None;
    ``flags``: per frame, why it is physiologically implausible ("" when it is not, see
    :func:`implausible_frames`); ``posture``: (N, 11) the :data:`POSTURE_COLUMNS`.
    """

    frames: Frames
    girdle: str
    flags: np.ndarray
    posture: np.ndarray
    ik: object = None

    @property
    def n(self) -> int:
        return self.frames.n


def motion_kinematics(model, motion, mode: str = "static", girdle: str | None = None,
                      hand_load_kg: float | None = None, cutoff_hz: float | str = "auto",
                      markers="auto") -> Kinematics:
    """The :class:`Kinematics` of a motion: its frames, girdle, plausibility and posture.

    ``markers``: with the ``ik`` girdle, which markers are fitted
    (:func:`musclefit.ik.choose_placement`: ``"auto"``, ``"opening"``, ``"model"`` or a
    static trial's path)."""
    girdle = default_girdle(model, motion, girdle)
    _check_markers(girdle, markers)
    frames, gsrc, ik = _frames(model, motion, mode, girdle, hand_load_kg, cutoff_hz, markers=markers)
    return Kinematics(frames=frames, girdle=gsrc, flags=implausible_frames(motion, frames),
                      posture=posture_values(model, frames.R), ik=ik)


#: Frames whose kinematics are built together when a long static motion is taken a chunk
#: at a time (:func:`iter_kinematics`): memory bounded, and the same frames as at once.
KIN_CHUNK = 65536


def iter_kinematics(model, motion, mode: str = "static", girdle: str | None = None,
                    hand_load_kg: float | None = None, cutoff_hz: float | str = "auto",
                    chunk: int = KIN_CHUNK, markers="auto"):
    """The :class:`Kinematics` of a motion a chunk of ``chunk`` frames at a time: yields
    ``(first_frame, Kinematics)``.

    Static motions are taken in chunks (each frame's kinematics are its own; the
    plausibility check of a chunk's first frame sees the frame before), so memory does
    not grow with a long recording's length beyond the motion itself. Dynamic mode (the
    derivatives filter the whole recording) and landmark IK (warm-started through the
    recording) build the whole motion at once.
    """
    n = motion.n_frames
    girdle = default_girdle(model, motion, girdle)
    _check_markers(girdle, markers)
    whole = mode == "dynamic" or girdle == "ik" or n <= chunk
    if whole:
        yield 0, motion_kinematics(model, motion, mode, girdle, hand_load_kg, cutoff_hz, markers=markers)
        return
    for a in range(0, n, chunk):
        a0 = max(a - 1, 0)  # the frame before, for the one-frame jump and speed checks
        sub = motion[a0:min(a + chunk, n)]
        frames, gsrc, ik = _frames(model, sub, mode, girdle, hand_load_kg, cutoff_hz, first_frame=a0, markers=markers)
        flags = implausible_frames(sub, frames)
        if a0 < a:
            frames = _slice(frames, slice(1, None))
            flags = flags[1:]
        yield a, Kinematics(frames=frames, girdle=gsrc, flags=flags, posture=posture_values(model, frames.R), ik=ik)


def _slice(frames: Frames, sl: slice) -> Frames:
    return Frames(**{k: (v[sl] if isinstance(v, np.ndarray) else v) for k, v in frames.__dict__.items()})


def frames_from_motion(model, motion, mode: str = "static", girdle: str | None = None,
                       hand_load_kg: float | None = None, cutoff_hz: float | str = "auto") -> tuple[Frames, str]:
    """The :class:`~musclefit.statics.Frames` of a motion, and the girdle source used
    (the frames of :func:`motion_kinematics`, without the plausibility and posture)."""
    frames, gsrc, _ = _frames(model, motion, mode, default_girdle(model, motion, girdle), hand_load_kg, cutoff_hz)
    return frames, gsrc


def default_girdle(model, motion, girdle: str | None) -> str | None:
    """The girdle source used when none is asked for, where it depends on the file: ``ik``
    for a .trc or .c3d landmark file with the scapula's landmarks (fitting musclefit's own
    model to them, on the closed chain); otherwise None (decided by :func:`_frames`:
    ``measured`` for a motion with clavicle and scapula angles, else ``rhythm``)."""
    if girdle is not None or hasattr(model, "frames_from_motion") or motion.coordinates is not None:
        return girdle
    src = Path(str(motion.source))
    if src.suffix.lower() in (".trc", ".c3d") and "scapula" in motion.measured_bones and src.is_file():
        return "ik"
    return girdle


def _check_markers(girdle, markers) -> None:
    """``markers`` other than the default are for the ``ik`` girdle only: refused elsewhere,
    rather than silently unused."""
    if girdle != "ik" and not (isinstance(markers, str) and markers == "auto"):
        raise ProblemError(f"--markers {markers}: the markers are fitted by the ik girdle only (a .trc or .c3d "
                           f"landmark file, --girdle ik), not by --girdle {girdle or 'measured/rhythm'}; leave "
                           "--markers out, or use --girdle ik")


def _frames(model, motion, mode, girdle, hand_load_kg, cutoff_hz, first_frame=0, markers="auto"):
    if mode not in ("static", "dynamic"):
        raise ProblemError(f"mode {mode!r} is not 'static' or 'dynamic'")
    if hasattr(model, "frames_from_motion"):  # a model read from an .osim file: its own coordinates
        if mode != "static":
            raise ProblemError(f"model {model.name}: dynamic mode is not available for a model read from an .osim "
                               "file yet; solve it in static mode")
        if girdle not in (None, "measured", "model coordinates"):
            raise ProblemError(f"model {model.name}: the girdle comes from the motion's own coordinates; "
                               f"--girdle {girdle} is for musclefit's model files")
        frames = model.frames_from_motion(motion, hand_load_kg)
        return frames, "model coordinates", None
    ik = None
    if motion.coordinates is not None and not motion.measured_bones:
        R = _rotations_from_coordinates(model, motion)
        gsrc = "model coordinates"
    elif girdle == "ik":
        from .ik import choose_placement, inverse_kinematics, read_landmarks

        src = Path(str(motion.source))
        if src.suffix.lower() not in (".trc", ".c3d") or not src.is_file():
            raise MotionDataError(f"{motion.source}: --girdle ik fits the model to landmarks: give the .trc or .c3d "
                                  "landmark file itself (this motion has bone angles only)")
        inp = read_landmarks(model, src)
        placed = choose_placement(model, inp, markers)  # on the file's own opening frames
        sub = inp.at_times(np.asarray(motion.time, float))  # the motion's frames (it may be a part of the file)
        ik = inverse_kinematics(model, sub.positions, landmark_positions=None if placed is None else placed.markers,
                                placement=placed, time=sub.time, rows=sub.rows, source=sub.source)
        if ik.n_frames != motion.n_frames:
            raise MotionDataError(f"{src}: IK gave {ik.n_frames} frames for a motion of {motion.n_frames}")
        R = ik.rotations
        gsrc = "ik"
    else:
        if girdle is None:
            girdle = "measured" if {"clavicle", "scapula"} <= set(motion.measured_bones) else "rhythm"
        motion = fill_girdle(model, motion, girdle, first_frame)
        R = model_rotations_from_isb(model, motion.rotations())
        gsrc = girdle
    n = motion.n_frames
    g_lab = np.array([0.0, -float(np.linalg.norm(model.spec.gravity)), 0.0])
    E_T = isb_axes(model)["thorax"]
    if motion.thorax is not None:
        QT = motion.thorax_rotation()
        gravity = np.einsum("ij,nkj,k->ni", E_T, QT, g_lab)
    else:
        gravity = np.broadcast_to(E_T @ g_lab, (n, 3))
    load = motion.hand_load_kg if hand_load_kg is None else np.full(n, float(hand_load_kg))
    if hand_load_kg is not None and (not math.isfinite(hand_load_kg) or hand_load_kg < 0):
        raise ProblemError(f"hand load {hand_load_kg} kg: give a mass >= 0 kg")
    frames = make_frames(model, R, motion.elbow_flexion, motion.forearm_pronation,
                         0.0 if load is None else load, gravity)
    cutoff = None
    if mode == "dynamic":
        if isinstance(cutoff_hz, str):  # "auto": Winter's residual analysis of this recording's rotations
            from .motion.residual import rotation_cutoff

            cutoff_hz, info = rotation_cutoff(R, np.asarray(motion.time))
            cutoff_hz = float(cutoff_hz)
            cutoff = dict(info.summary(), chosen="auto")
        else:
            cutoff = dict(cutoff_hz=float(cutoff_hz), chosen="given")
        frames = _with_dynamics(model, frames, motion.time, cutoff_hz)
    frames = Frames(**{**frames.__dict__, "time": np.asarray(motion.time), "cutoff": cutoff})
    return frames, gsrc, ik


def _rotations_from_coordinates(model, motion) -> np.ndarray:
    from .statics import frames_from_coordinates

    names = model.coordinate_names
    missing = [c for c in names if c not in motion.coordinates]
    if missing:
        other = f" (they are coordinates of the {motion.model} model)" if motion.model else ""
        raise MotionDataError(f"{motion.source}: coordinates {', '.join(missing)} of model {model.name} are not in "
                              f"the file{other}; give the motion as a musclefit CSV or a .trc landmark file, whose "
                              "ISB angles any model takes")
    q = np.column_stack([motion.coordinates[c] for c in names])
    return frames_from_coordinates(model, q).R


def _with_dynamics(model, frames: Frames, t: np.ndarray, cutoff_hz: float) -> Frames:
    """Angular velocities and accelerations of the bones, accelerations of the (lumped)
    centres of mass and velocities of the joint centres, by the smoothing differentiator of
    :mod:`musclefit.motion.derivatives` (zero-lag Butterworth at ``cutoff_hz``); the
    elements' lengthening rates follow in :func:`musclefit.statics.assemble`."""
    from .motion.derivatives import differentiate, rotation_kinematics
    from .statics import _hand_com, body_points

    if frames.n < 5:
        raise MotionDataError("dynamic mode needs at least 5 frames to differentiate")
    omega, alpha = [], []
    for k in range(3):
        _, w, a = rotation_kinematics(frames.R[:, k], t, cutoff_hz=cutoff_hz)
        omega.append(w)
        alpha.append(a)
    omega = np.stack(omega, 1)
    alpha = np.stack(alpha, 1)
    origins, com = body_points(model, frames)
    sp = model.spec
    m_h = sp.bones["humerus"].mass
    m_f = sum(sp.bones[x].mass for x in ("ulna", "radius", "hand"))
    hand = _hand_com(model, frames, {"origins": origins})
    mass_h = m_h + m_f + frames.hand_load
    c_h = (m_h * com[:, 2] + m_f * com[:, 3] + frames.hand_load[:, None] * hand) / mass_h[:, None]
    coms = np.stack([com[:, 0], com[:, 1], c_h], 1)
    d = differentiate(coms.reshape(frames.n, 9), t, cutoff_hz=cutoff_hz)
    dv = differentiate(origins.reshape(frames.n, 9), t, cutoff_hz=cutoff_hz)
    return Frames(**{**frames.__dict__, "omega": omega, "alpha": alpha, "com_acc": d.second.reshape(frames.n, 3, 3),
                     "origin_velocity": dv.first.reshape(frames.n, 3, 3)})


#: The posture columns of every results row, after ``objective``: the humerothoracic angles,
#: the girdle's ISB angles (whatever their source: measured, rhythm, IK) and the contact gaps.
POSTURE_COLUMNS = ("humerus.plane", "humerus.elevation", "humerus.axial",
                   "clavicle.y", "clavicle.x", "clavicle.z", "scapula.y", "scapula.x", "scapula.z",
                   "st.ts.gap", "st.ai.gap")


def posture_values(model, R: np.ndarray) -> np.ndarray:
    """(N, 11) the :data:`POSTURE_COLUMNS` of frames with bone rotations ``R`` (N, 3, 3, 3).

    For a model read from an .osim file the bone frames are taken as the ISB frames (as
    OpenSim's shoulder models define them) and the contact distances are NaN."""
    from .motion.euler import decompose

    if hasattr(model, "input_names"):
        Q = dict(zip(("clavicle", "scapula", "humerus"), np.moveaxis(np.asarray(R, float), 1, 0)))
        h = decompose("YXY", Q["humerus"])
        h[:, 1] = -h[:, 1]
        return np.column_stack([h, decompose("YXZ", Q["clavicle"]), decompose("YXZ", Q["scapula"]),
                                np.full((len(h), 2), np.nan)])
    Q = isb_from_model_rotations(model, R)
    h = decompose("YXY", Q["humerus"])
    h[:, 1] = -h[:, 1]  # elevation positive up
    return np.column_stack([h, decompose("YXZ", Q["clavicle"]), decompose("YXZ", Q["scapula"]),
                            contact_distances(model, R)])


def rotations_from_results(model, table) -> np.ndarray:
    """(N, 3, 3, 3) rotations of clavicle, scapula, humerus (bone -> thorax, model frames)
    rebuilt from a results table's posture columns (the inverse of :func:`posture_values`).

    Raises
    ------
    MusclefitError
        The table lacks a posture column (results of musclefit 0.1 have no girdle columns).
    """
    from .motion.euler import compose

    missing = [c for c in POSTURE_COLUMNS[:9] if c not in table.columns]
    if missing:
        raise MusclefitError(f"the results have no {', '.join(missing)} column(s) (written by an older musclefit?); "
                             "solve the motion again to get the girdle angles")
    h = table[list(POSTURE_COLUMNS[:3])].to_numpy(float).copy()
    h[:, 1] = -h[:, 1]  # elevation is stored positive up; ISB YXY has it negative
    Q = {"humerus": compose("YXY", h),
         "clavicle": compose("YXZ", table[list(POSTURE_COLUMNS[3:6])].to_numpy(float)),
         "scapula": compose("YXZ", table[list(POSTURE_COLUMNS[6:9])].to_numpy(float))}
    return model_rotations_from_isb(model, Q)


def humerus_angles(model, R: np.ndarray) -> np.ndarray:
    """(N, 3) humerothoracic plane of elevation, elevation (positive up) and axial rotation,
    rad: the ISB YXY angles of the model's humerus, with the elevation sign turned."""
    from .motion.euler import decompose

    Q = isb_from_model_rotations(model, R)["humerus"]
    a = decompose("YXY", Q)
    a[:, 1] = -a[:, 1]
    return a


#: Physiological limits a frame is checked against (documented, deliberately generous: a
#: frame beyond them is flagged, never silently reported as a plausible ``optimal``).
PLAUSIBLE = dict(
    angle_deg=360.0,          # any measured Euler angle (a larger one is a unit or unwrapping error)
    speed_deg_s=3000.0,       # bone angular speed between frames (pitching peaks near 7000 for the
                              # humerus' axial rotation; arm raises and daily tasks stay far below 1000)
    jump_deg=90.0,            # rotation of a bone from one frame to the next, whatever the rate
    elbow_deg=(-15.0, 175.0), # elbow flexion (hyperextension to full flexion)
    pronation_deg=(-120.0, 200.0),
    hand_load_kg=50.0,
)


def implausible_frames(motion, frames: Frames) -> np.ndarray:
    """Per frame, why it is physiologically implausible ("" when it is not): angles beyond
    :data:`PLAUSIBLE`, one-frame jumps or angular speeds of a bone, elbow and forearm angles,
    hand loads."""
    n = frames.n
    why = [[] for _ in range(n)]
    lim = PLAUSIBLE
    for bone in ("clavicle", "scapula", "humerus", "thorax"):
        a = getattr(motion, bone, None)
        if a is not None:
            bad = np.abs(np.degrees(np.asarray(a))) > lim["angle_deg"]
            for i in np.flatnonzero(bad.any(axis=1)):
                why[i].append(f"{bone} angle {np.degrees(np.asarray(a)[i][bad[i]][0]):.4g} deg")
    if n > 1:
        t = np.asarray(frames.time if frames.time is not None else motion.time, float)
        dt = np.diff(t)
        for k, bone in enumerate(("clavicle", "scapula", "humerus")):
            Rk = frames.R[:, k]
            rel = np.einsum("nji,njk->nik", Rk[:-1], Rk[1:])
            ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))
            speed = ang / dt
            for i in np.flatnonzero((ang > lim["jump_deg"]) | (speed > lim["speed_deg_s"])):
                why[i + 1].append(f"{bone} turned {ang[i]:.3g} deg in {dt[i]:.3g} s ({speed[i]:.3g} deg/s)")
    for name, key in (("elbow", "elbow_deg"), ("pronation", "pronation_deg")):
        v = np.degrees(np.asarray(frames.elbow if name == "elbow" else frames.pronation, float))
        lo, hi = lim[key]
        for i in np.flatnonzero((v < lo) | (v > hi)):
            why[i].append(f"{name} {v[i]:.4g} deg outside [{lo:g}, {hi:g}]")
    load = np.asarray(frames.hand_load, float)
    for i in np.flatnonzero(load > lim["hand_load_kg"]):
        why[i].append(f"hand load {load[i]:.4g} kg above {lim['hand_load_kg']:g} kg")
    return np.array(["implausible: " + "; ".join(w) if w else "" for w in why], dtype=object)


