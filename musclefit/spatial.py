r"""Rotations, once: numpy (vectorised over frames) and CasADi (symbolic), with the ISB rules.

Every rotation matrix in musclefit comes from this module. A rotation matrix ``R`` of a
bone maps the bone's coordinates to its reference frame's, so its columns are the bone's
axes in the reference frame; a stack of frames has shape ``(n, 3, 3)``.

Conventions
-----------
Elementary rotations (right-handed, active):

.. math::

    R_x(\theta) = \begin{bmatrix}1&0&0\\0&c&-s\\0&s&c\end{bmatrix},\quad
    R_y(\theta) = \begin{bmatrix}c&0&s\\0&1&0\\-s&0&c\end{bmatrix},\quad
    R_z(\theta) = \begin{bmatrix}c&-s&0\\s&c&0\\0&0&1\end{bmatrix}.

Euler sequences are *intrinsic* (rotating axes, as the ISB and OpenSim use them):
``"ABC"`` means :math:`R = R_A(\theta_1) R_B(\theta_2) R_C(\theta_3)`, which equals
:class:`scipy.spatial.transform.Rotation` ``.from_euler("ABC", ...)`` (upper case =
intrinsic). Which sequence is used where:

==========  ==========================================================  ==================
sequence    used for                                                    middle angle
==========  ==========================================================  ==================
``"YXZ"``   clavicle and scapula relative to the thorax (ISB, Wu 2005)  [-pi/2, pi/2]
``"YXY"``   humerus relative to the thorax (ISB: plane of elevation,    [-pi, 0] (``isb``)
            elevation, axial rotation)
``"YXY"``   Song 2018 clavicle-scapula chain, theta4..theta6            [0, pi]
            (:mod:`musclefit.girdle.song2018`)                          (``positive``)
``"ZXY"``   thorax relative to the laboratory                           [-pi/2, pi/2]
``"XYZ"``   OpenSim ``orientation`` and ``xyz_body_rotation``           compose only
            (``SimTK::Rotation::setRotationToBodyFixedXYZ``):
            :func:`rot_xyz`
==========  ==========================================================  ==================

Branch and gimbal-lock rules of :func:`decompose` (they make the angles unique)
------------------------------------------------------------------------------
- Tait-Bryan sequences (``YXZ``, ``ZXY``): the middle angle lies in
  :math:`[-\pi/2, \pi/2]`. At :math:`|\theta_2| = \pi/2` only
  :math:`\theta_1 \pm \theta_3` is defined.
- Proper sequence ``YXY``, two branches, both kept on purpose:

  * ``branch="isb"`` (the default): elevation :math:`\theta_2 \in [-\pi, 0]` (Wu 2005:
    "elevation (negative)"), so that with the right arm abducted in the coronal plane
    the plane of elevation is 0 and the elevation -90 deg, and with forward flexion the
    plane of elevation is +90 deg. Used by every humerothoracic angle in musclefit
    (:mod:`musclefit.motion`, the pipeline, the cross-checks).
  * ``branch="positive"``: :math:`\theta_2 \in [0, \pi]`, scipy's range for proper
    sequences and the Song 2018 paper's (their theta5 is an elevation-like angle of
    the robot chain; ``song2018._canonical`` keeps theta5 in [0, pi)). Used only by
    ``Song2018Chain.initial_guess`` (through ``girdle._rot.euler_yxy``), where the guess
    must be on the same branch as the solver's canonical form.

  The two are the same rotation: :math:`(a, b, c) \equiv (a + \pi, -b, c + \pi)`.
  At :math:`\theta_2 \in \{0, \pm\pi\}` only :math:`\theta_1 \pm \theta_3` is defined.
- "Singular" means :math:`|\sin\theta_2| <` :data:`SINGULAR_TOL` (Tait-Bryan: the cosine).
  There the first angle is the previous frame's (0 for a first or single frame, so a
  run of singular frames keeps the last regular frame's value) and all the rest goes
  into the third angle, solved from the residual rotation
  :math:`R_{a_3}(\theta_3) = R_{a_2}(\theta_2)^T R_{a_1}(\theta_1)^T R`. (scipy instead
  sets the *third* angle to 0 and warns.) Just outside the band the angles are still
  computed exactly by ``atan2``: physically ill-conditioned, but :func:`compose`
  reproduces the rotation to rounding error.
- With ``unwrap=True`` (default) the first and third angles of a time series are made
  continuous (``numpy.unwrap``); the first frame's lie in :math:`(-\pi, \pi]`.
- The middle angle comes from ``atan2`` of its sine and cosine (``middle="atan2"``,
  default, accurate next to gimbal lock too) or, for the girdle solvers, from the one
  matrix entry that holds it (``middle="entry"``: ``arcsin``/``arccos``); the two agree
  on rotation matrices and differ only on matrices that are nearly orthonormal, such as
  published 4-digit ones (see :func:`decompose`).

For every proper rotation ``R`` and every sequence and branch,
``compose(seq, decompose(seq, R))`` equals ``R`` to rounding error.

API
---
numpy (shapes ``(3, 3)`` for one rotation, ``(n, 3, 3)`` for frames):
:func:`elementary`, :func:`compose`, :func:`decompose`, :func:`rot_xyz`,
:func:`axis_angle`, :func:`skew`, :func:`as_scipy`.

CasADi (SX, MX or DM; casadi is imported on first use, so the numpy half needs only
numpy): :func:`ca_rot_x`, :func:`ca_rot_y`, :func:`ca_rot_z`, :func:`ca_elementary`,
:func:`ca_compose` (any three axes, e.g. Song 2018's ``"ZXZ"``), :func:`ca_rot_xyz`,
:func:`ca_skew`, :func:`ca_axis_angle`.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = [
    "SEQUENCES", "SINGULAR_TOL", "BRANCHES",
    "elementary", "compose", "decompose", "rot_xyz", "axis_angle", "skew", "as_scipy",
    "ca_rot_x", "ca_rot_y", "ca_rot_z", "ca_elementary", "ca_compose", "ca_rot_xyz", "ca_skew",
    "ca_axis_angle",
]

#: The Euler sequences :func:`compose` and :func:`decompose` know (ISB shoulder and thorax).
SEQUENCES = ("YXZ", "YXY", "ZXY")

#: Below this value of |sin| (YXY) or |cos| (Tait-Bryan) of the middle angle, the
#: decomposition is treated as singular (see the module docstring).
SINGULAR_TOL = 1e-12

#: Range of the middle angle of :func:`decompose` by sequence and branch.
BRANCHES = {
    ("YXZ", "isb"): (-np.pi / 2, np.pi / 2),
    ("ZXY", "isb"): (-np.pi / 2, np.pi / 2),
    ("YXY", "isb"): (-np.pi, 0.0),
    ("YXY", "positive"): (0.0, np.pi),
}

_AXIS = {"X": 0, "Y": 1, "Z": 2}


# =========================================================================== numpy
def _axis_name(axis: str) -> str:
    a = str(axis).upper()
    if a not in _AXIS:
        raise ValueError(f"axis must be 'X', 'Y' or 'Z', got {axis!r}")
    return a


def elementary(axis: str, angle) -> np.ndarray:
    """Elementary rotation matrices about one coordinate axis.

    Parameters
    ----------
    axis : {"X", "Y", "Z"} (lower case accepted)
    angle : array_like, shape (n,) or scalar, radians

    Returns
    -------
    ndarray, shape (n, 3, 3) (or (3, 3) for a scalar angle)
        E.g. :math:`R_x(\\theta) = [[1, 0, 0], [0, c, -s], [0, s, c]]`.
    """
    axis = _axis_name(axis)
    a = np.asarray(angle, dtype=float)
    scalar = a.ndim == 0
    a = np.atleast_1d(a)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    out = np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)
    return out[0] if scalar else out


def _check_sequence(sequence: str) -> str:
    if sequence not in SEQUENCES:
        raise ValueError(f"unknown Euler sequence {sequence!r}; known: {', '.join(SEQUENCES)}")
    return sequence


def _check_branch(sequence: str, branch: str) -> str:
    if (sequence, branch) not in BRANCHES:
        known = sorted({b for s, b in BRANCHES if s == sequence})
        raise ValueError(f"Euler sequence {sequence!r} has no branch {branch!r}; known: {', '.join(known)}")
    return branch


def _matrices(rotations) -> np.ndarray:
    if hasattr(rotations, "as_matrix"):  # a scipy Rotation
        rotations = rotations.as_matrix()
    return np.asarray(rotations, dtype=float)


def compose(sequence: str, angles) -> np.ndarray:
    """Rotation matrices from intrinsic Euler angles.

    .. math:: R = R_{a_1}(\\theta_1) R_{a_2}(\\theta_2) R_{a_3}(\\theta_3)

    Parameters
    ----------
    sequence : {"YXZ", "YXY", "ZXY"}
    angles : array_like, shape (n, 3) or (3,), radians

    Returns
    -------
    ndarray, shape (n, 3, 3) or (3, 3)
    """
    _check_sequence(sequence)
    ang = np.asarray(angles, dtype=float)
    single = ang.ndim == 1
    ang = np.atleast_2d(ang)
    if ang.shape[-1] != 3:
        raise ValueError(f"angles must have 3 columns, got shape {np.shape(angles)}")
    r = (
        elementary(sequence[0], ang[:, 0])
        @ elementary(sequence[1], ang[:, 1])
        @ elementary(sequence[2], ang[:, 2])
    )
    return r[0] if single else r


def _decompose_raw(sequence: str, r: np.ndarray, branch: str, middle: str):
    """Angles frame by frame with atan2; returns (t1, t2, t3, singular mask)."""
    if sequence == "YXZ":
        # R = Ry(a) Rx(b) Rz(c): R[1,2] = -sin b, R[0,2] = sin a cos b, R[2,2] = cos a cos b,
        # R[1,0] = cos b sin c, R[1,1] = cos b cos c.
        sb = np.clip(-r[:, 1, 2], -1.0, 1.0)
        cb = np.hypot(r[:, 1, 0], r[:, 1, 1])
        t2 = np.arctan2(sb, cb) if middle == "atan2" else np.arcsin(sb)
        t1 = np.arctan2(r[:, 0, 2], r[:, 2, 2])
        t3 = np.arctan2(r[:, 1, 0], r[:, 1, 1])
        singular = cb < SINGULAR_TOL
    elif sequence == "ZXY":
        # R = Rz(a) Rx(b) Ry(c): R[2,1] = sin b, R[0,1] = -sin a cos b, R[1,1] = cos a cos b,
        # R[2,0] = -cos b sin c, R[2,2] = cos b cos c.
        sb = np.clip(r[:, 2, 1], -1.0, 1.0)
        cb = np.hypot(r[:, 2, 0], r[:, 2, 2])
        t2 = np.arctan2(sb, cb) if middle == "atan2" else np.arcsin(sb)
        t1 = np.arctan2(-r[:, 0, 1], r[:, 1, 1])
        t3 = np.arctan2(-r[:, 2, 0], r[:, 2, 2])
        singular = cb < SINGULAR_TOL
    else:  # YXY
        # R = Ry(a) Rx(b) Ry(c): second column (sin a sin b, cos b, cos a sin b),
        # second row (sin b sin c, cos b, -sin b cos c). Divide the atan2 arguments by
        # sin b, whose sign the branch fixes: -|sin b| (isb) or +|sin b| (positive).
        sb_abs = np.hypot(r[:, 0, 1], r[:, 2, 1])
        cb = np.clip(r[:, 1, 1], -1.0, 1.0)
        t2 = np.arctan2(sb_abs, cb) if middle == "atan2" else np.arccos(cb)
        if branch == "isb":
            t2 = -t2
            t1 = np.arctan2(-r[:, 0, 1], -r[:, 2, 1])
            t3 = np.arctan2(-r[:, 1, 0], r[:, 1, 2])
        else:
            t1 = np.arctan2(r[:, 0, 1], r[:, 2, 1])
            t3 = np.arctan2(r[:, 1, 0], -r[:, 1, 2])
        singular = sb_abs < SINGULAR_TOL
    return t1, t2, t3, singular


def _fix_singular(sequence: str, r: np.ndarray, t1: np.ndarray, t2: np.ndarray, t3: np.ndarray,
                  singular: np.ndarray) -> None:
    """Apply the documented rule at singular frames, in place (t1 = previous frame's t1)."""
    # previous regular frame's t1 (forward fill), 0 before the first regular frame
    idx = np.where(singular, -1, np.arange(len(t1)))
    idx = np.maximum.accumulate(idx)
    fill = np.where(idx >= 0, t1[np.maximum(idx, 0)], 0.0)
    k = np.flatnonzero(singular)
    t1[k] = fill[k]
    # the residual rotation M = R_{a2}(t2)^T R_{a1}(t1)^T R must be R_{a3}(t3)
    m = (
        np.swapaxes(elementary(sequence[1], t2[k]), -1, -2)
        @ np.swapaxes(elementary(sequence[0], t1[k]), -1, -2)
        @ r[k]
    )
    j = _AXIS[sequence[2]]
    i1, i2 = (j + 1) % 3, (j + 2) % 3
    # R_j(t)[i2, i1] = sin t, R_j(t)[i1, i1] = cos t for a cyclic (i1, i2) pair.
    t3[k] = np.arctan2(m[:, i2, i1], m[:, i1, i1])


def decompose(sequence: str, rotations, *, unwrap: bool = True, branch: str = "isb",
              middle: str = "atan2") -> np.ndarray:
    """Intrinsic Euler angles of rotation matrices (inverse of :func:`compose`).

    Parameters
    ----------
    sequence : {"YXZ", "YXY", "ZXY"}
    rotations : array_like, shape (n, 3, 3) or (3, 3), or a scipy ``Rotation``
        Proper rotation matrices (orthonormal, det +1), e.g. a bone's axes as columns in
        the reference frame.
    unwrap : bool
        Make the first and third angles continuous along the frames (no +-2 pi jumps).
    branch : {"isb", "positive"}
        Range of the middle angle (:data:`BRANCHES`): ``"isb"`` for every sequence
        (YXY: [-pi, 0]); ``"positive"`` for YXY only ([0, pi], scipy's and Song 2018's).
    middle : {"atan2", "entry"}
        How the middle angle is computed; the two agree to rounding error on rotation
        matrices. ``"atan2"`` (default): from its sine and cosine, one of them the norm of
        the pair of entries that also gives an outer angle (accurate everywhere, also next
        to gimbal lock). ``"entry"``: ``arcsin`` (Tait-Bryan) or ``arccos`` (YXY) of the one
        entry that holds its sine or cosine. They differ, by the departure from
        orthonormality, on matrices that are only nearly rotations, such as the 4-digit
        published :math:`{}^s_2R` of Song 2018; the girdle solvers use ``"entry"`` (what
        their results were computed with, ``girdle._rot``), everything else ``"atan2"``.

    Returns
    -------
    ndarray, shape (n, 3) or (3,), radians
        Branch and gimbal-lock rules in the module docstring. For every input,
        ``compose(sequence, decompose(sequence, R))`` equals ``R`` to rounding error.
    """
    _check_sequence(sequence)
    _check_branch(sequence, branch)
    if middle not in ("atan2", "entry"):
        raise ValueError(f"middle must be 'atan2' or 'entry', got {middle!r}")
    r = _matrices(rotations)
    single = r.ndim == 2
    r = r.reshape(-1, 3, 3)
    t1, t2, t3, singular = _decompose_raw(sequence, r, branch, middle)
    if np.any(singular):
        _fix_singular(sequence, r, t1, t2, t3, singular)
    if unwrap and len(t1) > 1:
        t1 = np.unwrap(t1)
        t3 = np.unwrap(t3)
    out = np.stack([t1, t2, t3], axis=-1)
    return out[0] if single else out


def rot_xyz(angles) -> np.ndarray:
    """Body-fixed X-Y-Z rotation, as OpenSim's ``orientation`` and ``xyz_body_rotation``.

    .. math:: R = R_x(\\theta_1)\\,R_y(\\theta_2)\\,R_z(\\theta_3),\\qquad
              x_{\\text{parent}} = R\\,x_{\\text{child}} + \\text{translation}

    (``SimTK::Rotation::setRotationToBodyFixedXYZ``; checked against OpenSim in
    ``tests/test_wrapping_opensim.py``).

    Parameters
    ----------
    angles : array_like, shape (3,) or (n, 3), radians

    Returns
    -------
    ndarray, shape (3, 3) or (n, 3, 3)
    """
    ang = np.asarray(angles, dtype=float)
    single = ang.ndim == 1
    ang = np.atleast_2d(ang)
    if ang.shape[-1] != 3:
        raise ValueError(f"angles must have 3 entries (x, y, z), got shape {np.shape(angles)}")
    r = elementary("X", ang[:, 0]) @ elementary("Y", ang[:, 1]) @ elementary("Z", ang[:, 2])
    return r[0] if single else r


def skew(r) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) with ``skew(r) @ f = r x f``."""
    r = np.asarray(r, dtype=float)
    z = np.zeros(r.shape[:-1])
    return np.stack([np.stack([z, -r[..., 2], r[..., 1]], -1),
                     np.stack([r[..., 2], z, -r[..., 0]], -1),
                     np.stack([-r[..., 1], r[..., 0], z], -1)], -2)


def axis_angle(axis, angle) -> np.ndarray:
    """Rotations by ``angle`` (rad) about the axis ``axis`` (normalised here), Rodrigues.

    .. math:: R = I + \\sin\\theta\\,[u]_\\times + (1 - \\cos\\theta)\\,[u]_\\times^2

    Parameters
    ----------
    axis : array_like, shape (3,)
        Need not be unit length (it must not be zero).
    angle : float or array_like, shape (n,)

    Returns
    -------
    ndarray, shape (3, 3) for a scalar angle, (n, 3, 3) for n angles
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = skew(a)
    t = np.asarray(angle, dtype=float)
    s = np.sin(t)[..., None, None]
    c = (1 - np.cos(t))[..., None, None]
    return np.eye(3) + s * K + c * (K @ K)


def quaternions(rotations) -> np.ndarray:
    """Unit quaternions (..., 4), scalar last (x, y, z, w), of rotation matrices (..., 3, 3).

    The branch-free choice of the largest of the trace and the diagonal (Shepperd 1978), as
    :meth:`scipy.spatial.transform.Rotation.from_matrix` makes it for proper rotations."""
    R = np.asarray(rotations, dtype=float)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    n = R.shape[0]
    tr = np.trace(R, axis1=1, axis2=2)
    dec = np.column_stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2], tr])
    choice = np.argmax(dec, axis=1)
    q = np.empty((n, 4))
    m = choice == 3
    q[m, 0] = R[m, 2, 1] - R[m, 1, 2]
    q[m, 1] = R[m, 0, 2] - R[m, 2, 0]
    q[m, 2] = R[m, 1, 0] - R[m, 0, 1]
    q[m, 3] = 1.0 + tr[m]
    for i in range(3):
        m = choice == i
        if not m.any():
            continue
        j, k = (i + 1) % 3, (i + 2) % 3
        q[m, i] = 1.0 - tr[m] + 2.0 * R[m, i, i]
        q[m, j] = R[m, j, i] + R[m, i, j]
        q[m, k] = R[m, k, i] + R[m, i, k]
        q[m, 3] = R[m, k, j] - R[m, j, k]
    q /= np.linalg.norm(q, axis=1)[:, None]
    return q.reshape(*shape, 4)


def davenport(rotations, axes) -> np.ndarray:
    r"""Intrinsic Davenport angles (..., 3) of rotations (..., 3, 3) about ``axes`` (3, 3), rows
    :math:`n_1, n_2, n_3` with :math:`n_1 \perp n_2` and :math:`n_2 \perp n_3`:
    :math:`R = R(n_1, \theta_1) R(n_2, \theta_2) R(n_3, \theta_3)`, each angle in
    :math:`[-\pi, \pi)`, :math:`\theta_2 - \lambda \in [0, \pi]` (:math:`\lambda` the angle of
    :math:`n_3` from :math:`n_1` about :math:`n_1 \times n_2`); at the gimbal lock (the second
    rotation 0 or :math:`\pi` from it) the third angle is 0.

    The quaternion method of Bernardes & Viollet (2022, PLoS ONE 17:e0276302) for the
    extrinsic sequence reversed, as :meth:`scipy.spatial.transform.Rotation.as_davenport`
    computes it (``"intrinsic"``; checked against it in ``tests/test_spatial.py``), without
    importing scipy.spatial (half a second of start-up).
    """
    ax = np.asarray(axes, dtype=float)
    ax = ax / np.linalg.norm(ax, axis=1)[:, None]
    if abs(ax[0] @ ax[1]) >= 1e-7 or abs(ax[1] @ ax[2]) >= 1e-7:
        raise ValueError("davenport: consecutive axes must be orthogonal")
    q = quaternions(rotations)
    n1, n2, n3 = ax[2], ax[1].copy(), ax[0]  # intrinsic: the extrinsic sequence reversed
    nc = np.cross(n1, n2)
    lamb = math.atan2(float(n3 @ nc), float(n3 @ n1))
    flip = lamb < 0.0  # the other set of angles, as the Euler-angle convention has it
    if flip:
        n2, nc, lamb = -n2, -nc, -lamb
    ql = np.r_[math.sin(lamb / 2.0) * n2, math.cos(lamb / 2.0)]
    # q_trans = ql * q (Hamilton product, scalar last)
    v, w = q[..., :3], q[..., 3]
    qv = ql[3] * v + w[..., None] * ql[:3] + np.cross(ql[:3], v)
    a = ql[3] * w - v @ ql[:3]
    b, c, d = qv @ n1, qv @ n2, qv @ nc
    half_sum, half_diff = np.arctan2(b, a), np.arctan2(d, c)
    t2 = 2.0 * np.arctan2(np.hypot(c, d), np.hypot(a, b))
    eps = 1e-7
    lock0, lockpi = np.abs(t2) <= eps, np.abs(t2 - math.pi) <= eps
    regular = ~(lock0 | lockpi)
    t1 = np.where(regular, half_sum + half_diff, np.where(lock0, 2.0 * half_sum, 2.0 * half_diff))
    t3 = np.where(regular, half_sum - half_diff, 0.0)
    t2 = t2 - lamb
    if flip:
        t2 = -t2
    out = np.stack([t1, t2, t3], axis=-1)
    return (out + math.pi) % (2.0 * math.pi) - math.pi


def as_scipy(rotations):
    """A :class:`scipy.spatial.transform.Rotation` of (n, 3, 3) or (3, 3) matrices.

    For scipy's own tools (quaternions, rotation vectors, slerp, means); go back with
    ``.as_matrix()``. :func:`decompose` also takes a ``Rotation`` directly.
    """
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(rotations, dtype=float))


# =========================================================================== CasADi
def _ca():
    import casadi

    return casadi


def ca_rot_x(a):
    r"""Rotation about x (SX/MX/DM or float): :math:`[[1,0,0],[0,c,-s],[0,s,c]]`."""
    ca = _ca()
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def ca_rot_y(a):
    r"""Rotation about y (SX/MX/DM or float): :math:`[[c,0,s],[0,1,0],[-s,0,c]]`."""
    ca = _ca()
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def ca_rot_z(a):
    r"""Rotation about z (SX/MX/DM or float): :math:`[[c,-s,0],[s,c,0],[0,0,1]]`."""
    ca = _ca()
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


_CA_ROT = {"X": ca_rot_x, "Y": ca_rot_y, "Z": ca_rot_z}


def ca_elementary(axis: str, a):
    """Symbolic elementary rotation about ``axis`` ("X", "Y", "Z", any case)."""
    return _CA_ROT[_axis_name(axis)](a)


def _ca_angles(angles, n: int = 3):
    ca = _ca()
    if isinstance(angles, (ca.SX, ca.MX, ca.DM)):
        if angles.numel() != n:
            raise ValueError(f"expected {n} angles, got shape {angles.shape}")
        return [angles[i] for i in range(n)]
    a = list(angles)
    if len(a) != n:
        raise ValueError(f"expected {n} angles, got {len(a)}")
    return a


def ca_compose(sequence: str, angles):
    """Symbolic intrinsic Euler rotation :math:`R_{a_1}(\\theta_1) R_{a_2}(\\theta_2) R_{a_3}(\\theta_3)`.

    ``sequence`` is any three axes (``"YXZ"``, ``"YXY"``, ``"ZXY"``, ``"ZXZ"``, ``"XYZ"``...);
    ``angles`` a 3-vector (SX/MX/DM) or a sequence of three scalars (symbolic or numbers).
    """
    ca = _ca()
    if len(sequence) != 3:
        raise ValueError(f"an Euler sequence has three axes, got {sequence!r}")
    a = _ca_angles(angles)
    return ca.mtimes(ca.mtimes(ca_elementary(sequence[0], a[0]), ca_elementary(sequence[1], a[1])),
                     ca_elementary(sequence[2], a[2]))


def ca_rot_xyz(angles):
    """Symbolic :func:`rot_xyz` (OpenSim body-fixed X-Y-Z): :math:`R_x R_y R_z`."""
    return ca_compose("XYZ", angles)


def ca_skew(v):
    """3x3 skew matrix of a 3-vector (SX/MX/DM or 3 numbers): ``ca_skew(v) @ f = v x f``."""
    ca = _ca()
    x, y, z = _ca_angles(v)
    return ca.vertcat(ca.horzcat(0, -z, y), ca.horzcat(z, 0, -x), ca.horzcat(-y, x, 0))


def ca_axis_angle(axis, angle):
    """Rodrigues rotation about ``axis`` by a symbolic (or numeric) ``angle``.

    A numeric ``axis`` (3 numbers, normalised here) is a constant of the expression; a
    symbolic one (SX/MX 3-vector) is normalised symbolically, so the result is
    differentiable in it too (it must not be zero).

    .. math:: R = I + \\sin\\theta\\,[u]_\\times + (1 - \\cos\\theta)\\,[u]_\\times^2
    """
    ca = _ca()
    if isinstance(axis, (ca.SX, ca.MX)):
        u = axis / ca.norm_2(axis)
        k = ca_skew(u)
        return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * ca.mtimes(k, k)
    a = np.asarray(axis, float).reshape(-1)
    a = a / np.linalg.norm(a)
    k = ca.DM([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)
