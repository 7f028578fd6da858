"""Checks of the dynamic terms: inertial loads, an independent inverse dynamics, a known motion.

Dynamic mode (:func:`musclefit.kinematics.frames_from_motion` with ``mode="dynamic"``) adds to
the right-hand side of the 18 equilibrium equations (:func:`musclefit.statics.body_loads`),
for each bone of mass :math:`m`, centre of mass :math:`c`, inertia :math:`I` about it, with
:math:`P` its proximal joint centre,

.. math::

    \\Delta F = m\\,a_c, \\qquad
    \\Delta M_P = I\\alpha + \\omega \\times I\\omega + (c - P) \\times m\\,a_c,

the *inertial loads* (:func:`inertial_loads`: dynamic minus static right-hand side; gravity
cancels). :math:`\\omega, \\alpha` come from the smoothed rotation matrices and :math:`a_c`
from the smoothed centres of mass (:mod:`musclefit.motion.derivatives`).

:func:`chain_inverse_dynamics` computes the same loads of the humerus (forearm and hand
lumped, elbow fixed) independently: the lumped mass properties by the parallel-axis
theorem from the model's bones (not with :mod:`musclefit.statics`), the motion as the
coordinates of a Denavit-Hartenberg chain (three prismatic joints carrying the GH centre,
then three intersecting revolute joints, a Cardan sequence about axes chosen so that the
recording's main rotation is about the first one and the middle angle stays far from its
singularity), those coordinates smoothed and differentiated (joint space, as OpenSim does,
instead of rotation-matrix entries), and the loads by recursive Newton-Euler
(:class:`musclefit.serial.ChainDynamics`, checked there against a Lagrangian derivation).

:func:`synthetic_arm_raise` gives landmark trajectories of a known, smooth arm raise with
scapular rotation (the subject's own landmark geometry, rigidly moved), optionally with
Gaussian landmark noise, to bound the errors of the dynamic terms against the truth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MotionDataError, ProblemError

__all__ = ["inertial_loads", "dynamic_frames", "lumped_humerus", "chain_inverse_dynamics",
           "lab_rotation", "synthetic_arm_raise", "raise_profile", "LumpedBody", "opensim_inverse_dynamics",
           "seth_trial", "check_trial", "synthetic_errors"]


# --------------------------------------------------------------------------- loads
def dynamic_frames(model, frames, time, cutoff_hz: float):
    """``frames`` with the dynamic terms at ``cutoff_hz``, by the pipeline's own code
    (:func:`musclefit.kinematics._with_dynamics`), so what is checked is what is solved."""
    from ..kinematics import _with_dynamics

    return _with_dynamics(model, frames, np.asarray(time, dtype=float), float(cutoff_hz))


def inertial_loads(model, frames) -> dict[str, np.ndarray]:
    """Right-hand sides of the equilibrium equations of dynamic ``frames``, split.

    Returns
    -------
    dict
        ``"dynamic"``, ``"static"`` (N, 18): :func:`musclefit.statics.body_loads` with and
        without the dynamic terms (rows as :data:`musclefit.statics.EQ_NAMES`; N and N m);
        ``"inertial"``: their difference (:math:`m a_c` and :math:`\\Delta M_P` above);
        ``"gh_moment"``, ``"gh_gravity_moment"`` (N, 3): the inertial and static moment of
        the humerus group about GH (rows 15-17), thorax (model) frame.
    """
    from ..statics import Frames, body_loads, body_points

    if not frames.dynamic:
        raise ProblemError("inertial_loads needs dynamic frames (omega, alpha, com_acc)")
    o, com = body_points(model, frames)
    geo = {"origins": o, "com": com}
    bd = body_loads(model, frames, geo)
    st = Frames(**{**frames.__dict__, "omega": None, "alpha": None, "com_acc": None, "origin_velocity": None})
    bs = body_loads(model, st, geo)
    di = bd - bs
    return {"dynamic": bd, "static": bs, "inertial": di, "gh_moment": di[:, 15:18], "gh_gravity_moment": bs[:, 15:18]}


def lab_rotation(model, motion) -> np.ndarray:
    """(N, 3, 3) rotations taking vectors of the model's thorax frame into the laboratory
    frame of the motion's landmarks: :math:`v_{lab} = Q_T E_T^T v_{model}` (``E_T`` the ISB
    thorax axes in the model frame, ``Q_T`` the ISB thorax in the laboratory; the inverse of
    the map :func:`musclefit.kinematics.frames_from_motion` applies to gravity)."""
    from ..kinematics import isb_axes

    E = isb_axes(model)["thorax"]
    n = motion.n_frames
    Q = motion.thorax_rotation() if motion.thorax is not None else np.broadcast_to(np.eye(3), (n, 3, 3))
    return np.einsum("nij,kj->nik", Q, E)


# --------------------------------------------------------------------------- lumped humerus
@dataclass(frozen=True)
class LumpedBody:
    """Mass properties of a rigid group in its base bone's frame.

    Attributes
    ----------
    mass : float
        [kg]
    com : ndarray (3,)
        Centre of mass from the bone frame's origin (GH for the humerus), bone axes [m].
    inertia : ndarray (3, 3)
        About the centre of mass, bone axes [kg m^2].
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def _axis_rotation(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def lumped_humerus(model, elbow_flexion: float | None = None, pronation: float | None = None,
                   hand_load_kg: float = 0.0) -> LumpedBody:
    """Humerus, ulna, radius, hand (and a load at the hand's centre of mass) as one rigid
    body at a fixed elbow flexion and pronation [rad] (the model's defaults when None).

    Written from the model file's data alone (not with :mod:`musclefit.statics`): the ulna
    turns about ``elbow_axis`` at ``elbow_location`` (humerus frame) by the flexion, the
    radius and hand about ``pronation_axis`` at ``pronation_location`` (ulna frame) by the
    pronation; then

    .. math::

        m = \\sum_i m_i, \\quad c = \\frac{1}{m}\\sum_i m_i c_i, \\quad
        I = \\sum_i R_i I_i R_i^T + m_i\\,(\\lVert d_i\\rVert^2 E - d_i d_i^T),
        \\; d_i = c_i - c.
    """
    sp = model.spec
    fa = sp.forearm
    q_e = fa.default_elbow_flexion if elbow_flexion is None else float(elbow_flexion)
    q_p = fa.default_pronation if pronation is None else float(pronation)
    Ru = _axis_rotation(fa.elbow_axis, q_e)
    Rr = Ru @ _axis_rotation(fa.pronation_axis, q_p)
    o_u = np.asarray(fa.elbow_location, dtype=float)
    o_r = o_u + Ru @ np.asarray(fa.pronation_location, dtype=float)
    parts = [(sp.bones["humerus"], np.eye(3), np.zeros(3)), (sp.bones["ulna"], Ru, o_u),
             (sp.bones["radius"], Rr, o_r), (sp.bones["hand"], Rr, o_r)]
    masses = [float(b.mass) for b, _, _ in parts]
    coms = [o + R @ np.asarray(b.com, dtype=float) for b, R, o in parts]
    inert = [R @ np.asarray(b.inertia, dtype=float) @ R.T for b, R, _ in parts]
    if hand_load_kg:
        masses.append(float(hand_load_kg))
        coms.append(coms[3].copy())  # the load at the hand's centre of mass, as in statics
        inert.append(np.zeros((3, 3)))
    m = sum(masses)
    c = sum(mi * ci for mi, ci in zip(masses, coms)) / m
    E = np.eye(3)
    I = sum(Ii + mi * (float(d @ d) * E - np.outer(d, d))
            for mi, ci, Ii in zip(masses, coms, inert) for d in [ci - c])
    return LumpedBody(m, c, I)


# --------------------------------------------------------------------------- the chain
_H = math.pi / 2
# Three prismatic joints along the base Z, X, Y axes (checked in _chain): the GH centre.
_PRISMATIC = ((_H, _H), (_H, _H), (0.0, 0.0))  # (alpha, theta) of each
# Three revolute joints with intersecting, mutually perpendicular axes (base Y, -X, Z at
# q = 0 before the orienting links): a Cardan sequence.
_REVOLUTE = ((_H, 0.0), (_H, _H), (0.0, 0.0))


def _zxz(G: np.ndarray) -> tuple[float, float, float]:
    """Angles (a, b, c) with G = Rz(a) Rx(b) Rz(c) (for the two orienting DH links)."""
    b = math.acos(max(-1.0, min(1.0, G[2, 2])))
    if abs(math.sin(b)) < 1e-9:  # a pure turn about z: all of it in a
        return math.atan2(G[1, 0], G[0, 0]), b, 0.0
    return math.atan2(G[0, 2], -G[1, 2]), b, math.atan2(G[2, 0], G[2, 1])


def _main_axis(R: np.ndarray, i_ref: int) -> np.ndarray:
    """Unit axis about which the rotations R (n, 3, 3) turn most, relative to frame i_ref:
    the first principal direction of the rotation vectors of R_i R_ref^T."""
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_matrix(np.einsum("nij,kj->nik", R, R[i_ref])).as_rotvec()
    _, s, vt = np.linalg.svd(rv, full_matrices=False)
    if s[0] < 1e-9:
        return np.array([0.0, 1.0, 0.0])
    return vt[0]


def _chain(axis: np.ndarray):
    """The DH chain whose first revolute axis (at q = 0) is ``axis`` (base frame)."""
    from ..serial import DHChain, DHLink

    links = [DHLink(a, 0.0, th, 0.0, "prismatic", f"gh_{k}") for k, (a, th) in zip("zxy", _PRISMATIC)]
    pre = DHChain(tuple(links))
    B3 = pre.forward_frames(np.zeros(3))[-1][:3, :3]
    # Q turns the first revolute axis (base Y without orienting links) onto `axis`;
    # orienting links G = B3^T Q B3 = Rz(a) Rx(b) Rz(c) as two fixed DH rows
    n = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    u = np.cross(helper, n)
    u /= np.linalg.norm(u)
    Q = np.column_stack([u, n, np.cross(u, n)])  # e_x -> u, Y -> n, e_z -> u x n: proper
    a, b, c = _zxz(B3.T @ Q @ B3)
    links += [DHLink(b, 0.0, a, 0.0, "fixed", "orient_1"), DHLink(0.0, 0.0, c, 0.0, "fixed", "orient_2")]
    links += [DHLink(al, 0.0, th, 0.0, "revolute", f"gh_r{k + 1}") for k, (al, th) in enumerate(_REVOLUTE)]
    ch = DHChain(tuple(links), name="humerus on a GH point chain")
    F = ch.forward_frames(np.zeros(ch.n_dof))
    w = [F[i - 1, :3, 2] for i in (5, 6, 7)]  # joint axes z_{i-1} of revolute links 5-7, base frame
    W = np.column_stack([w[2], -w[1], w[0]])  # e_x <- w3, e_y <- -w2, e_z <- w1 (proper)
    if not (np.allclose(W.T @ W, np.eye(3), atol=1e-9) and np.linalg.det(W) > 0 and np.allclose(w[0], n, atol=1e-9)):
        raise ProblemError("internal: the DH chain's revolute axes are not the intended Cardan frame")
    return ch, W, F[-1, :3, :3]


def _cardan_zyx(X: np.ndarray) -> np.ndarray:
    """(n, 3) angles (a, b, c) with X = Rz(a) Ry(b) Rx(c), unwrapped along the frames."""
    b = -np.arcsin(np.clip(X[:, 2, 0], -1.0, 1.0))
    a = np.arctan2(X[:, 1, 0], X[:, 0, 0])
    c = np.arctan2(X[:, 2, 1], X[:, 2, 2])
    return np.column_stack([np.unwrap(a), b, np.unwrap(c)])


def chain_inverse_dynamics(model, frames, time, cutoff_hz: float, *, method: str = "butterworth") -> dict:
    """Net load on the humerus group at GH by recursive Newton-Euler on a DH chain.

    The chain: base = the thorax (model) frame, taken as inertial as in musclefit; three
    prismatic joints put its origin on the GH centre :math:`o_{GH}(t)` of ``frames``; two
    fixed rows orient the revolute part; three revolute joints turn the last link, which
    carries :func:`lumped_humerus` (at the frames' elbow flexion and pronation, which must
    be constant), so that :math:`R_6(q(t)) = R_h(t)\\,C` with :math:`R_h` the humerus
    rotation of ``frames`` and :math:`C = R_h(t_{ref})^T R_6(0)` (``t_ref`` the middle of
    the humerus's excursion about its main axis of rotation, which is the first revolute
    axis: the middle Cardan angle then stays small). The revolute coordinates are the Cardan angles of
    :math:`W^T R_6 R_6(0)^T W = R_z(q_4) R_y(-q_5) R_x(q_6)`, :math:`W` the joint axes at
    :math:`q = 0`; then :math:`q` is smoothed and differentiated by
    :func:`musclefit.motion.derivatives.differentiate` (``method``, ``cutoff_hz``) and
    :math:`\\tau, f_i, n_i` follow from :meth:`musclefit.serial.ChainDynamics.inverse_dynamics`
    with the measured (unsmoothed) :math:`q` for the posture, as musclefit uses the measured
    rotations for its lever arms and inertia.

    Returns
    -------
    dict
        ``"force"``, ``"moment"`` (N, 3): force on the humerus group and moment about GH,
        thorax frame, that the rest of the body (GH reaction and muscles) must apply,
        gravity included (musclefit's rows 12-17 of the dynamic right-hand side);
        ``"force_inertial"``, ``"moment_inertial"``: the same with no gravity (the inertial
        loads); ``"q"``, ``"qd"``, ``"qdd"`` (N, 6); ``"cardan_middle_max_deg"``: largest
        \\|q_5\\| (90 is singular).
    """
    from ..serial import ChainDynamics, LinkInertia
    from ..statics import body_points
    from .derivatives import differentiate

    t = np.asarray(time, dtype=float).reshape(-1)
    n = frames.n
    if t.size != n:
        raise MotionDataError(f"time has {t.size} samples, the frames {n}")
    for name in ("elbow", "pronation", "hand_load"):
        v = np.asarray(getattr(frames, name))
        if np.ptp(v) > 1e-9:
            raise ProblemError(f"chain_inverse_dynamics: the {name} varies; the chain lumps the forearm rigidly")
    g = np.broadcast_to(np.asarray(frames.gravity, dtype=float), (n, 3))
    body = lumped_humerus(model, float(frames.elbow[0]), float(frames.pronation[0]), float(frames.hand_load[0]))
    origins, _ = body_points(model, frames)
    gh = origins[:, 2]
    Rh = frames.R[:, 2]
    # reference posture: the frame at the middle of the humerus's excursion about its main axis
    i0 = int(np.argmin(np.linalg.norm(gh - gh.mean(0), axis=1)))
    axis0 = _main_axis(Rh, i0)
    from scipy.spatial.transform import Rotation

    ang = Rotation.from_matrix(np.einsum("nij,kj->nik", Rh, Rh[i0])).as_rotvec() @ axis0
    i_ref = int(np.argmin(np.abs(ang - 0.5 * (ang.min() + ang.max()))))
    axis = _main_axis(Rh, i_ref)
    ch, W, R60 = _chain(axis)
    C = Rh[i_ref].T @ R60
    X = np.einsum("ji,njk,lk,lm->nim", W, Rh @ C, R60, W)
    cz = _cardan_zyx(X)
    q = np.column_stack([gh[:, 2], gh[:, 0], gh[:, 1], cz[:, 0], -cz[:, 1], cz[:, 2]])
    # check the chain reproduces the posture (GH point and humerus rotation)
    T = np.stack([ch.forward(q[i]) for i in (0, n // 2, n - 1)])
    want_R = np.stack([Rh[i] @ C for i in (0, n // 2, n - 1)])
    if np.abs(T[:, :3, 3] - gh[[0, n // 2, n - 1]]).max() > 1e-9 or np.abs(T[:, :3, :3] - want_R).max() > 1e-9:
        raise ProblemError("internal: the DH chain does not reproduce the recorded posture")
    d = differentiate(q, t, method=method, cutoff_hz=cutoff_hz)
    li = [LinkInertia() for _ in range(ch.n_links - 1)]
    li.append(LinkInertia(body.mass, tuple(C.T @ body.com), tuple(map(tuple, C.T @ body.inertia @ C))))
    dyn = ChainDynamics(ch, tuple(li))
    k = 5  # link of the first revolute joint: the load the (massless) orienting link puts on it, about GH
    r = dyn.inverse_dynamics(q, d.first, d.second, g=(0.0, 0.0, 0.0))
    out = {"force_inertial": r["f_joint"][:, :, k], "moment_inertial": r["n_joint"][:, :, k]}
    # the loads are linear in g: add gravity frame by frame (it turns in the thorax frame
    # when the thorax moves in the laboratory) from the loads of the three unit gravities
    zero = np.zeros_like(q)
    f, m = out["force_inertial"].copy(), out["moment_inertial"].copy()
    for j in range(3):
        r = dyn.inverse_dynamics(q, zero, zero, g=tuple(np.eye(3)[j]))
        f += g[:, j, None] * r["f_joint"][:, :, k]
        m += g[:, j, None] * r["n_joint"][:, :, k]
    out.update(force=f, moment=m)
    out.update(q=q, qd=d.first, qdd=d.second, cardan_middle_max_deg=float(np.degrees(np.abs(q[:, 4]).max())))
    return out


# --------------------------------------------------------------------------- a known motion
def raise_profile(t, t_rest: float = 1.0, t_raise: float = 3.0, t_hold: float = 1.0) -> np.ndarray:
    """0 -> 1 -> 0: rest, raise, hold, lower, rest; minimum-jerk ramps
    :math:`s(u) = 10u^3 - 15u^4 + 6u^5` (zero velocity and acceleration at both ends)."""
    t = np.asarray(t, dtype=float)

    def ramp(u):
        u = np.clip(u, 0.0, 1.0)
        return u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)

    up = ramp((t - t_rest) / t_raise)
    down = 1.0 - ramp((t - t_rest - t_raise - t_hold) / t_raise)
    return np.where(t < t_rest + t_raise + 0.5 * t_hold, up, down)


def synthetic_arm_raise(rate: float, *, t_raise: float = 3.0, elevation_deg: float = 110.0,
                        plane_deg: float = 60.0, axial_deg: float = 23.0, noise_mm: float = 0.0,
                        seed: int = 0, t_rest: float = 1.0, t_hold: float = 1.0,
                        wobble_deg: float = 0.0, wobble_hz: float = 1.3,
                        source: str | Path | None = None):
    """Landmark trajectories of a known arm raise (a :class:`musclefit.motion.trc.Landmarks`).

    The landmarks of the first frame of a recording (default: the shipped Seth 2019 FLX01
    trial) are moved rigidly, thorax fixed:

    - humerus landmarks (GH, elbow centre, EL) about GH by
      :math:`\\exp(\\hat n\\,\\varphi(t))\\exp(\\hat u\\,\\psi(t))`, :math:`n` the axis of
      elevation in the plane ``plane_deg`` (ISB: 0 abduction, 90 flexion),
      :math:`\\varphi = ` ``elevation_deg`` :math:`s(t) + ` ``wobble_deg`` :math:`\\sin(2\\pi`
      ``wobble_hz`` :math:`t)\\,s(t)` (a real oscillation of the arm while it is up, to check
      that a chosen cut-off keeps it), :math:`u` the humerus's long axis,
      :math:`\\psi = ` ``axial_deg`` :math:`s(t)`;
    - scapula landmarks (AA, TS, AI) and GH about the sternoclavicular joint (estimated as
      :func:`musclefit.motion.trc.estimate_clavicle_landmarks` does) by
      :math:`\\exp(\\hat n\\,\\varphi/3)\\exp(\\hat y\\,0.15 s)`: an upward rotation of a third
      of the elevation and some protraction, so GH moves with the girdle;

    :math:`s(t)` = :func:`raise_profile`. Noise: independent Gaussian, ``noise_mm`` RMS per
    coordinate, on every landmark (thorax too), from ``numpy.random.default_rng(seed)``.
    """
    from scipy.spatial.transform import Rotation

    from ..sources import SETH_MARKERS
    from .frames import Frame, scapula_frame, thorax_frame_from_midpoints
    from .trc import Landmarks, estimate_clavicle_landmarks, read_trc

    src = Path(source) if source is not None else SETH_MARKERS / "FLX01.trc"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = read_trc(src)
    need = ("ij", "centijc7", "centpxt8", "ts", "aa", "ai", "gu", "centelbow", "EpL")
    missing = [k for k in need if k not in base.positions]
    if missing:
        raise MotionDataError(f"{src}: the synthetic raise needs the Seth 2019 landmarks; missing {missing}")
    p0 = {k: base.positions[k][0] for k in need}
    T = 2 * t_rest + 2 * t_raise + t_hold
    n = int(round(T * rate)) + 1
    t = np.arange(n) / float(rate)
    s = raise_profile(t, t_rest, t_raise, t_hold)
    th = thorax_frame_from_midpoints(p0["ij"], p0["centijc7"], p0["centpxt8"])
    sc_fr = scapula_frame(p0["aa"], p0["ts"], p0["ai"])
    sc, _ = estimate_clavicle_landmarks(
        p0["ij"][None], Frame(th.origin[None], th.rotation[None]),
        np.atleast_1d(np.linalg.norm(p0["centijc7"] - p0["centpxt8"])), p0["aa"][None],
        Frame(sc_fr.origin[None], sc_fr.rotation[None]), np.atleast_1d(np.linalg.norm(p0["aa"] - p0["ts"])))
    sc = sc[0]
    RT = th.rotation
    p = math.radians(plane_deg)
    n_h = RT @ np.array([-math.cos(p), 0.0, math.sin(p)])  # turns the hanging arm towards the plane
    phi = math.radians(elevation_deg) * s + math.radians(wobble_deg) * np.sin(2 * math.pi * wobble_hz * t) * s
    u = p0["gu"] - p0["centelbow"]
    u = u / np.linalg.norm(u)
    psi = math.radians(axial_deg) * s
    Rh = Rotation.from_rotvec(n_h[None] * phi[:, None]) * Rotation.from_rotvec(u[None] * psi[:, None])
    Rs = (Rotation.from_rotvec(n_h[None] * (phi / 3.0)[:, None])
          * Rotation.from_rotvec(RT[:, 1][None] * (0.15 * s)[:, None]))
    pos = {k: np.repeat(p0[k][None], n, axis=0) for k in ("ij", "centijc7", "centpxt8")}
    for k in ("ts", "aa", "ai", "gu"):
        pos[k] = sc + Rs.apply(p0[k] - sc)
    for k in ("centelbow", "EpL"):
        pos[k] = pos["gu"] + Rh.apply(p0[k] - p0["gu"])
    if noise_mm:
        rng = np.random.default_rng(seed)
        pos = {k: v + rng.normal(scale=noise_mm * 1e-3, size=v.shape) for k, v in pos.items()}
    return Landmarks(Path(f"<synthetic arm raise {rate:g} Hz, {noise_mm:g} mm>"), t, pos, np.arange(n) + 1, "m",
                     float(rate))


# --------------------------------------------------------------------------- OpenSim
def opensim_inverse_dynamics(ik_path, cutoff_hz: float, *, model_path=None, decimate: int = 1,
                             hold=("ground_thorax",), timeout: float | None = 600.0) -> dict:
    """OpenSim 4.6's InverseDynamicsTool on an IK file, in a child process
    (:mod:`musclefit.crosscheck.inverse_dynamics_ref`; OpenSim and casadi cannot share a
    process). Default model: the shipped Seth 2019 subject model without load.

    Returns
    -------
    dict
        The child's arrays (``time``, ``moment``, ``moment_inertial``, ``moment_gravity``
        (n, 3) N m about the GH centre, ground frame, ...) and ``summary``.

    Raises
    ------
    BackendError
        OpenSim is missing or failed (the message has the tail of its output).
    """
    import json
    import sys
    import tempfile

    from ..crosscheck._child import run_child
    from ..sources import SETH_OSIM

    model_path = Path(model_path) if model_path is not None else SETH_OSIM
    with tempfile.TemporaryDirectory(prefix="musclefit_id_") as tmp:
        req = {"model": str(Path(model_path).resolve()), "ik": str(Path(ik_path).resolve()),
               "out": str(Path(tmp) / "id.npz"), "workdir": str(Path(tmp) / "work"),
               "cutoff_hz": float(cutoff_hz), "decimate": int(decimate), "hold": list(hold)}
        (Path(tmp) / "request.json").write_text(json.dumps(req))
        cmd = [sys.executable, "-m", "musclefit.crosscheck.inverse_dynamics_ref", str(Path(tmp) / "request.json")]
        summary = run_child(cmd, f"OpenSim inverse dynamics of {ik_path}", timeout=timeout, cwd=tmp)
        with np.load(req["out"]) as data:
            out = {k: data[k] for k in data.files}
    out["summary"] = summary
    return out


# --------------------------------------------------------------------------- trials and bounds
def seth_trial(name: str, decimate: int = 1) -> dict:
    """A shipped Seth 2019 trial from its landmarks (``datasets/sources/seth2019/markers``),
    every ``decimate``-th frame kept (2: 50 Hz, to mimic a 50 Hz recording).

    Returns
    -------
    dict
        ``motion`` (:class:`~musclefit.motion.Motion`), ``hand_load_kg`` (2 for the x2
        trials), ``rate`` [Hz], ``ik`` (OpenSim IK file of the trial), ``osim`` (the Seth
        subject model with or without the 2 kg load), ``landmarks``.
    """
    import re
    import warnings

    from ..sources import SETH_IK, SETH_MARKERS, SETH_OSIM, SETH_OSIM_2KG
    from .trc import Landmarks, landmarks_to_motion, read_trc

    m = re.fullmatch(r"(ABD|FLX|SHRUG)(\d)(\d)", name)
    if not m:
        raise MotionDataError(f"{name!r} is not a shipped Seth 2019 trial (ABD01 ... SHRUG21)")
    if decimate < 1:
        raise MotionDataError(f"decimate must be >= 1, got {decimate}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ABD21's header miscounts its frames; all rows are read
        L = read_trc(SETH_MARKERS / f"{name}.trc")
    k = int(decimate)
    L = Landmarks(L.path, L.time[::k], {n: p[::k] for n, p in L.positions.items()}, L.lines[::k], L.units,
                  L.rate / k)
    load = 2.0 if m.group(2) == "2" else 0.0
    return {"motion": landmarks_to_motion(L), "hand_load_kg": load, "rate": L.rate, "landmarks": L,
            "ik": SETH_IK / f"{name}.mot", "osim": SETH_OSIM_2KG if load else SETH_OSIM}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(x) ** 2, axis=-1))))


def _peak(x: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(x, axis=-1)))


def check_trial(model, name: str, *, decimate: int = 1, cutoffs=(6.0, "auto"), opensim: bool = True) -> dict:
    """Dynamic terms of a shipped trial at each cut-off, against two inverse dynamics.

    For each cut-off (a number [Hz], or ``"auto"``: :func:`musclefit.motion.residual.
    rotation_cutoff` of the trial's rotations): musclefit's inertial moment at GH
    (:func:`inertial_loads`, peak and RMS of its magnitude, and against the peak gravity
    moment), the peak inertial moments of clavicle and scapula, :func:`chain_inverse_dynamics`
    (same model, same motion: RMS and largest difference of the inertial moment) and, with
    ``opensim``, OpenSim's InverseDynamicsTool on the Seth model with the shipped IK at the
    same cut-off and sampling (a different model and kinematics: RMS difference of the
    inertial moment in the laboratory frame, per-component correlation, and its own peaks).

    Returns
    -------
    dict
        ``trial``, ``rate_hz``, ``hand_load_kg``, ``residual`` (the analysis summary) and
        ``cutoffs``: a list of dicts, one per cut-off.
    """
    from ..kinematics import frames_from_motion
    from .residual import rotation_cutoff

    tr = seth_trial(name, decimate)
    motion = tr["motion"]
    # the girdle as the landmarks give it (ISB angles straight from them), as this check was
    # built: it is about the derivatives' filter, not the fit of the model to the markers
    frames, _ = frames_from_motion(model, motion, girdle="measured", hand_load_kg=tr["hand_load_kg"])
    auto, info = rotation_cutoff(frames.R, motion.time)
    Q = lab_rotation(model, motion)
    out = {"trial": name, "rate_hz": tr["rate"], "frames": motion.n_frames, "hand_load_kg": tr["hand_load_kg"],
           "residual": info.summary(), "cutoffs": []}
    for c in cutoffs:
        fc = auto if c == "auto" else float(c)
        il = inertial_loads(model, dynamic_frames(model, frames, motion.time, fc))
        M, G = il["gh_moment"], il["gh_gravity_moment"]
        ch = chain_inverse_dynamics(model, frames, motion.time, fc)
        row = {"cutoff": c if isinstance(c, str) else float(c), "cutoff_hz": float(fc),
               "gh_inertial_peak_Nm": _peak(M), "gh_inertial_rms_Nm": _rms(M), "gh_gravity_peak_Nm": _peak(G),
               "gh_inertial_over_gravity": _peak(M) / _peak(G),
               "gh_inertial_force_peak_N": _peak(il["inertial"][:, 12:15]),
               "clavicle_inertial_peak_Nm": _peak(il["inertial"][:, 3:6]),
               "scapula_inertial_peak_Nm": _peak(il["inertial"][:, 9:12]),
               "chain_rms_diff_Nm": _rms(M - ch["moment_inertial"]),
               "chain_max_diff_Nm": _peak(M - ch["moment_inertial"]),
               "chain_cardan_middle_max_deg": ch["cardan_middle_max_deg"]}
        if opensim:
            os_ = opensim_inverse_dynamics(tr["ik"], fc, model_path=tr["osim"], decimate=decimate)
            if os_["time"].size != motion.n_frames or np.abs(os_["time"] - motion.time).max() > 1e-6:
                raise ProblemError(f"{name}: the IK file's frames do not match the landmark file's")
            Ml = np.einsum("nij,nj->ni", Q, M)
            Mo = os_["moment_inertial"]
            row.update(opensim_inertial_peak_Nm=_peak(Mo), opensim_inertial_rms_Nm=_rms(Mo),
                       opensim_gravity_peak_Nm=_peak(os_["moment_gravity"]),
                       opensim_rms_diff_Nm=_rms(Ml - Mo),
                       opensim_corr=[float(np.corrcoef(Ml[:, j], Mo[:, j])[0, 1]) for j in range(3)],
                       opensim_distal_mass_kg=float(os_["distal_mass"]))
        out["cutoffs"].append(row)
    return out


_TRUTH_CACHE: dict = {}


def _truth(model, t_raise: float, rate_truth: float = 1000.0, **kw):
    """Noise-free dynamic terms of :func:`synthetic_arm_raise` at 1 kHz, differentiated
    with a 60 Hz cut-off (far above the motion's content: the filter changes nothing that
    matters, the central differences at 1 ms are exact to ~1e-6)."""
    from .trc import landmarks_to_motion
    from ..kinematics import frames_from_motion

    key = (id(model), float(t_raise), tuple(sorted(kw.items())))
    if key not in _TRUTH_CACHE:
        m = landmarks_to_motion(synthetic_arm_raise(rate_truth, t_raise=t_raise, **kw))
        fs, _ = frames_from_motion(model, m)
        fd = dynamic_frames(model, fs, m.time, 60.0)
        _TRUTH_CACHE[key] = (m.time, fd, inertial_loads(model, fd))
    return _TRUTH_CACHE[key]


def synthetic_errors(model, rate: float, noise_mm: float, *, t_raise: float = 3.0, seeds=range(5),
                     cutoffs=(6.0, "auto"), **kw) -> dict:
    """Errors of the dynamic terms of :func:`synthetic_arm_raise` with landmark noise.

    For each cut-off (``"auto"``: :func:`musclefit.motion.residual.rotation_cutoff`, chosen
    per noisy recording) and noise realisation (``seeds``): the largest error over the whole
    recording (ends included) of the humerus's :math:`\\omega` [rad/s] and :math:`\\alpha`
    [rad/s^2], of the inertial moment at GH [N m] (largest and RMS), and of the largest
    :math:`\\alpha` error of clavicle and scapula, against the noise-free truth; also the
    largest errors without the first and last 0.5 s (``*_interior``; the arm is at rest
    there, and the ends carry the filter's padding error); the worst over the seeds is
    reported, with the cut-offs chosen.
    """
    from ..kinematics import frames_from_motion
    from .residual import rotation_cutoff
    from .trc import landmarks_to_motion

    t_true, ft, il_t = _truth(model, t_raise, **kw)
    step = int(round(1000.0 / rate))
    if abs(1000.0 / rate - step) > 1e-9:
        raise ProblemError(f"rate {rate} Hz must divide 1000 Hz")
    sl = slice(None, None, step)
    M_t = il_t["gh_moment"][sl]
    keys = ("omega_max", "alpha_max", "moment_max", "moment_rms", "girdle_alpha_max",
            "omega_max_interior", "alpha_max_interior", "moment_max_interior")
    res = {str(c): {**{k: 0.0 for k in keys}, "cutoffs_hz": []} for c in cutoffs}
    # the interior: all but the first and last 0.5 s (both at rest), where the zero-lag
    # filter's odd padding pins the smoothed signal to the noisy end samples
    inner = slice(int(round(0.5 * rate)), -int(round(0.5 * rate)))
    for seed in seeds:
        m = landmarks_to_motion(synthetic_arm_raise(rate, t_raise=t_raise, noise_mm=noise_mm, seed=seed, **kw))
        if m.n_frames != t_true[sl].size or np.abs(m.time - t_true[sl]).max() > 1e-9:
            raise ProblemError("internal: the synthetic recording and its truth are not on one time grid")
        fs, _ = frames_from_motion(model, m)
        auto, _ = rotation_cutoff(fs.R, m.time)
        for c in cutoffs:
            fc = auto if c == "auto" else float(c)
            fd = dynamic_frames(model, fs, m.time, fc)
            M = inertial_loads(model, fd)["gh_moment"]
            r = res[str(c)]
            r["cutoffs_hz"].append(float(fc))
            ew, ea = fd.omega[:, 2] - ft.omega[sl, 2], fd.alpha[:, 2] - ft.alpha[sl, 2]
            for key, val in (("omega_max", _peak(ew)), ("alpha_max", _peak(ea)),
                             ("girdle_alpha_max", _peak(fd.alpha[:, :2] - ft.alpha[sl, :2])),
                             ("moment_max", _peak(M - M_t)), ("moment_rms", _rms(M - M_t)),
                             ("omega_max_interior", _peak(ew[inner])), ("alpha_max_interior", _peak(ea[inner])),
                             ("moment_max_interior", _peak((M - M_t)[inner]))):
                r[key] = max(r[key], val)
    truth = {"omega_peak": _peak(ft.omega[:, 2]), "alpha_peak": _peak(ft.alpha[:, 2]),
             "moment_peak": _peak(il_t["gh_moment"]), "moment_rms": _rms(il_t["gh_moment"]),
             "gravity_moment_peak": _peak(il_t["gh_gravity_moment"])}
    return {"rate_hz": float(rate), "noise_mm": float(noise_mm), "t_raise_s": float(t_raise),
            "seeds": len(list(seeds)), "truth": truth, "errors": res}
