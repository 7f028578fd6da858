r"""Inverse kinematics: the model's 9 coordinates that best fit measured landmarks, on the closed chain.

Per frame, with the thorax fixed, find the posture -- the joints' rotations :math:`R_{SC},
R_{AC}, R_{GH}`, reported as the coordinates :math:`q` (SC_y SC_z SC_x, AC_y AC_z AC_x, GH_y
GH_z GH_yy; ``model.coordinate_names``) -- that solves

.. math::

    \min\; f = \tfrac12 \sum_k w_k \lVert x_k - m_k \rVert^2
             + \rho \sum_J \big(1 - \cos\theta_J\big)
    \quad\text{subject to}\quad
    F_j = \sum_i \Big(\frac{p_{j,i} - c_i}{r_i}\Big)^2 - 1 = 0,\quad j \in \{TS, AI\},

where :math:`x_k` is model landmark k (on the clavicle, scapula or humerus) in the thorax
frame, :math:`m_k` the measured landmark in the same frame, :math:`w_k \ge 0` its weight (as
the marker weights of OpenSim's InverseKinematicsTool; 0 where the marker is missing in
that frame), :math:`p_j` the model's scapulothoracic contact points TS and AI
(``model.spec.contact_points``, not the TS and AI landmarks) and :math:`c, r` the thorax
ellipsoid's centre and radii: after the fit the scapula touches the thorax at both points.
:math:`\theta_J` is joint J's angle from the start (the Tikhonov term, below).

**Method.** Sequential quadratic programming, vectorised over all frames at once (numpy; no
per-frame Python loop). The unknowns of a step are the joints' local rotation increments
:math:`R_J \leftarrow R_J \exp([\delta_J]_\times)` (9 a frame), which, unlike the coordinates'
Euler sequences (the GH joint's Y-Z-Y locks at GH_z = 0), have no singularity. The increment
about axis :math:`\omega` (a column of bone J's rotation) through joint centre :math:`o_J`
moves every distal point by :math:`\partial x / \partial \delta = \omega \times (x - o_J)`;
with :math:`J` these Jacobians, :math:`W` the weights, :math:`r = x - m` and
:math:`A = \partial F / \partial \delta`, each iteration solves, for every frame, the KKT
system

.. math::

    \begin{bmatrix} H & A^T \\ A & 0 \end{bmatrix}
    \begin{bmatrix} \delta \\ \lambda \end{bmatrix}
    = -\begin{bmatrix} J^T W r + \rho\, g_\theta \\ F \end{bmatrix},
    \qquad H = J^T W J + \rho I + \Big[\sum_k w_k r_k \cdot \nabla^2 x_k
              + \sum_j \lambda_j \nabla^2 F_j\Big],

with the bracket (the exact Lagrangian Hessian's curvature terms, multipliers by least
squares) where that makes :math:`H` positive definite on the constraints' tangent space
(Newton; near a solution) and without it elsewhere (Gauss-Newton). Each step is capped at
0.5 rad a joint, then put back on the constraints by minimum-norm Newton steps
:math:`\delta = -A^T (A A^T)^{-1} F` (every iterate is feasible, so the line search compares
:math:`f` alone and no merit function cuts the steps: the Maratos effect), and a backtracking
(Armijo) line search takes it. A frame has converged when its step moves no landmark by
more than ``step_tol`` (1 nm by default). The Jacobians, the Hessian terms and the
kinematics (which reproduce the model's CasADi ``orientations`` to rounding error) are
checked against finite differences and CasADi in ``tests/test_ik.py``.

**The start** of a frame comes straight from its landmarks: the scapula's rotation and AC
centre by a least-squares rigid fit (Kabsch) of the model's scapula landmarks (GH counting as
the model's GH centre, fixed in the scapula), the humerus's rotation by a least-squares fit
(Wahba) of the directions from that GH centre to the humeral landmarks, the clavicle aimed
from SC at that AC centre with the least rotation from the model's reference posture. Every
eighth frame (:data:`SEED_EVERY`) is solved from that start, the others from the nearest of
those frames' solutions (a few centiseconds away: a few Newton steps). Then, frame to frame:
frames that did not converge, have too few landmarks, exceed ``threshold_m`` next to a frame
that does not, or where a bone turns by more than :data:`JUMP_DEG` from the previous frame
(and much more than around it), are solved again from the previous and the next frame's
solution, each keeping the lower cost, spreading along runs of frames (:func:`_retry`). With
landmarks the model cannot all meet, two quite different postures can fit about equally
well; where the best one changes the fit jumps, and the frame is flagged ``jump``.

**What the landmarks cannot decide.** Without a clavicle landmark (the Seth 2019 files have
none) the clavicle's twist about its SC-AC line moves no measured point; that direction is
taken out of every step and the clavicle held at the least rotation of the reference
posture's clavicle that aims it at the fitted AC centre (deterministic, independent of the
start and of the path; :func:`_untwist`). The Tikhonov term (``regularisation``
:math:`\rho`, 1e-8 m^2 by default: one radian from its centre costs as much as 0.1 mm of error
at one marker; its gradient is :math:`\sin\theta_J\, u_J` for joint J turned by
:math:`\theta_J` about :math:`u_J`; its centre is the frame's own direct start, or
``initial``) holds whatever else a frame's landmarks leave free (a frame with missing
markers follows its neighbour there); its pull on determined rotations is of order
:math:`\rho / (w \ell^2) \approx 10^{-6}` of their distance from the centre. The coordinates
are then decomposed from the rotations (:func:`coordinates_from_rotations`): unique but for
the two Euler branches, of which the one inside (else nearest) the model's ranges is kept;
at GH_z = 0 only GH_y + GH_yy is defined and GH_yy is 0.

**Landmarks** are musclefit's ISB names (:data:`musclefit.motion.trc.ISB_LANDMARKS`): those on
the moving bones (``model.spec.landmarks``: SC on the clavicle; AC, AA, TS, AI on the scapula;
GH, EL, EM on the humerus) and the elbow centre ``ELEM`` (midpoint of the model's EL and EM)
are fitted; thorax landmarks (IJ, PX, C7, T8, IJC7, PXT8) define the thorax frame and their
distances from the model's are reported, not fitted (the thorax is fixed). The model is not
scaled to the subject: what differs in size shows in the residuals (give a scaled model).

**Markers and landmarks.** What is fitted are the model's *markers*: its bony landmarks,
unless its file places the subject's markers (``[markers.<name>]``, written by ``musclefit
scale --static``) or the caller gives them (``landmark_positions``). Skin markers, or a
tracker's virtual landmarks, sit centimetres from the bony landmarks (20-60 mm over DAS4's AA,
TS and AI on the Seth 2019 trials), and fitting the bony landmarks to them bends the posture to
absorb the offset. :func:`place_markers` places the markers on a static trial as OpenSim's
MarkerPlacer does (:class:`MarkerPlacement`), and :func:`choose_placement` decides, for a
trial, which markers are fitted (the motion pipeline's default: the model's placed markers,
else markers placed on the trial's opening static frames, else the bony landmarks with a
warning). The bony landmarks keep defining the ISB frames.

Example
-------
>>> import musclefit
>>> from musclefit.ik import inverse_kinematics_file
>>> model = musclefit.load_model()
>>> ik = inverse_kinematics_file(model, "datasets/sources/seth2019/markers/ABD01.trc")  # doctest: +SKIP
>>> ik.rms.mean(), abs(ik.contact_gaps).max(), ik.flagged.sum()  # doctest: +SKIP
"""
from __future__ import annotations

import math
import os
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from .errors import MotionDataError, ProblemError

__all__ = [
    "FITTED_LANDMARKS",
    "IKInput",
    "IKResult",
    "MarkerPlacement",
    "MarkerPlacementWarning",
    "THORAX_LANDMARKS",
    "coordinates_from_rotations",
    "inverse_kinematics",
    "choose_placement",
    "inverse_kinematics_file",
    "model_landmarks",
    "place_markers",
    "read_landmarks",
    "static_window",
]

#: Landmarks IK can fit: musclefit's ISB names of points on the moving bones, and the elbow
#: centre ELEM (midpoint of EL and EM), in this order in every result.
FITTED_LANDMARKS = ("SC", "AC", "AA", "TS", "AI", "GH", "EL", "EM", "ELEM")
#: Landmarks of the (fixed) thorax: they define the thorax frame; reported, not fitted.
THORAX_LANDMARKS = ("IJ", "PX", "C7", "T8", "IJC7", "PXT8")
#: What the humerus needs: at least two of these, which with the GH centre give its rotation.
#: (The scapula needs three of the landmarks fixed in it, not in a line: AC, AA, TS, AI, and GH,
#: the model's GH centre.)
HUMERUS_NEEDS = ("EL", "EM", "ELEM")

#: A shoulder's landmarks lie this far apart (median of the pairwise distances, m): outside
#: it the length unit is wrong.
TYPICAL_SPREAD_M = (0.05, 0.6)
#: Refused outright (m): no human shoulder's landmarks have a median spread outside this.
PLAUSIBLE_SPREAD_M = (0.03, 1.5)

_UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
#: Largest rotation increment of a joint in one step (rad).
MAX_TURN = 0.5
#: Every this many frames a frame starts from its own landmarks; the others start from the
#: nearest such frame's solution.
SEED_EVERY = 8
#: A bone turning by more than this between consecutive frames (deg), and by JUMP_RATIO times
#: as much as in the intervals around them, marks a fit that changed basin: those frames are
#: solved again from their neighbours' postures, and flagged if it stays.
JUMP_DEG = 5.0
JUMP_RATIO = 4.0
#: Passes of that frame-to-frame retry (each reaches SEED_EVERY frames further along a run).
MAX_PASSES = 20
#: A humeral marker this close to the humerus's origin (m) stands for the GH centre in the
#: start of a frame (a marker placed on the humeral head).
START_GH_RADIUS = 0.05


# --------------------------------------------------------------------------- kinematics
def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class _Chain:
    r"""The open chain thorax -> clavicle -> scapula -> humerus, vectorised over frames.

    A posture is held as the joints' rotations ``Rj`` (N, 3, 3, 3): clavicle in thorax,
    scapula in clavicle, humerus in scapula. :meth:`evaluate` gives the bones' rotations,
    the joint centres, the landmarks, the contact-point functions and (with ``jac``) their
    derivatives with respect to the joints' local rotation increments
    :math:`R_J \leftarrow R_J \exp([\delta_J]_\times)` (9 per frame, 3 a joint), which
    have no singularity (the coordinates' Euler sequences do, at GH_z = 0).
    """

    BONES = ("clavicle", "scapula", "humerus")

    def __init__(self, model, landmarks: Mapping | None = None):
        sp = model.spec
        lms = dict(sp.landmarks)
        # the model's own marker set (placed on a static trial, ``[markers.<name>]`` of its
        # file) takes the place of the bony landmarks it names; ``landmarks`` of the caller
        # take the place of both
        lms.update(getattr(sp, "markers", None) or {})
        for k, v in (landmarks or {}).items():
            if k not in FITTED_LANDMARKS:
                raise ProblemError(f"landmark_positions: {k!r} is not a landmark IK fits; give positions for "
                                   f"{', '.join(FITTED_LANDMARKS)}")
            try:
                bone, pos = v
                pos = np.asarray(pos, float).reshape(3)
            except (TypeError, ValueError):
                raise ProblemError(f"landmark_positions[{k!r}]: give (bone, (x, y, z)) in metres, in the bone's "
                                   "frame") from None
            if bone not in self.BONES or not np.all(np.isfinite(pos)):
                raise ProblemError(f"landmark_positions[{k!r}]: bone {bone!r} must be one of "
                                   f"{', '.join(self.BONES)} and the position finite")
            lms[k] = (bone, pos)
        joints = ("SC", "AC", "GH")
        ax = np.array([a for j in joints for a in sp.joints[j].axes], float)
        self.axes = ax / np.linalg.norm(ax, axis=1)[:, None]
        self.K = np.stack([_skew(a) for a in self.axes])
        self.K2 = self.K @ self.K
        self.loc = [np.asarray(sp.joints[j].location, float) for j in joints]
        self.joint_of = np.repeat(np.arange(3), 3)  # joint of each increment (and coordinate)
        pos, bone = [], []
        for name in FITTED_LANDMARKS:
            if name == "ELEM" and "ELEM" not in lms:
                b1, p1 = lms["EL"]
                b2, p2 = lms["EM"]
                if b1 != b2:
                    raise ProblemError(f"{sp.path}: landmarks EL and EM are on different bones ({b1}, {b2})")
                bone.append(self.BONES.index(b1))
                pos.append(0.5 * (np.asarray(p1) + np.asarray(p2)))
                continue
            if name not in lms:
                raise ProblemError(f"{sp.path}: the model has no landmark {name!r}, which inverse kinematics needs")
            b, p = lms[name]
            if b not in self.BONES:
                raise ProblemError(f"{sp.path}: landmark {name!r} is on bone {b!r}, not on a moving bone")
            bone.append(self.BONES.index(b))
            pos.append(np.asarray(p, float))
        self.point_bone = np.array(bone)
        self.points = np.array(pos)  # (M, 3) in their bones' frames
        self.contact = np.stack([np.asarray(sp.contact_points[k], float) for k in ("TS", "AI")])
        self.centre = np.asarray(sp.ellipsoid_centre, float)
        self.radii = np.asarray(sp.ellipsoid_radii, float)
        # point k moves with increment j when j's joint is proximal to (or is) k's bone
        self.moves = (self.joint_of[:, None] <= self.point_bone[None, :]).astype(float)  # (9, M)
        self.moves_scapula = (self.joint_of <= 1).astype(float)  # (9,)
        self.moves3 = self.moves[::3]  # (3, M): per joint
        same = self.joint_of[:, None] == self.joint_of[None, :]
        self.same_joint = same
        self.proximal = self.joint_of[:, None] < self.joint_of[None, :]  # i's joint before j's
        self.thorax = {n: np.asarray(sp.landmarks[n][1], float) for n in ("IJ", "PX", "C7", "T8")
                       if n in sp.landmarks and sp.landmarks[n][0] == "thorax"}
        if len(self.thorax) == 4:
            self.thorax["IJC7"] = 0.5 * (self.thorax["IJ"] + self.thorax["C7"])
            self.thorax["PXT8"] = 0.5 * (self.thorax["PX"] + self.thorax["T8"])
        self.ranges = model.coordinate_ranges()
        self.reference = model.reference_coordinates()
        #: the clavicle's SC -> AC direction in its own frame: its twist about it moves no
        #: scapula or humerus point
        self.twist_axis = self.loc[1] / np.linalg.norm(self.loc[1])
        self.clavicle_ref = self.bone_rotations(self.joint_rotations(self.reference[None]))[0, 0]
        #: landmarks fixed in the scapula (for the start): index -> position in its frame; a
        #: humeral landmark near the humerus's origin (GH, or a GH marker placed on a static
        #: trial within START_GH_RADIUS of it) counts as the GH centre, fixed in the scapula
        self.scapula_like = {}
        for k, name in enumerate(FITTED_LANDMARKS):
            if self.point_bone[k] == 1:
                self.scapula_like[k] = self.points[k]
            elif self.point_bone[k] == 2 and np.linalg.norm(self.points[k]) < START_GH_RADIUS:
                self.scapula_like[k] = self.loc[2]

    def subset(self, keep) -> "_Chain":
        """The same chain with only landmarks ``keep`` (indices into :data:`FITTED_LANDMARKS`):
        the fit carries no landmark that no frame has."""
        import copy

        ch = copy.copy(self)
        keep = np.asarray(keep, dtype=int)
        ch.points, ch.point_bone = self.points[keep], self.point_bone[keep]
        ch.moves, ch.moves3 = self.moves[:, keep], self.moves3[:, keep]
        return ch

    def joint_rotations(self, q: np.ndarray) -> np.ndarray:
        """(N, 3, 3, 3) joint rotations at coordinates ``q`` (N, 9): each joint the product of
        its three rotations about moving axes (Rodrigues: I + sin K + (1 - cos) K^2)."""
        s, c = np.sin(q), np.cos(q)
        Re = np.eye(3) + s[:, :, None, None] * self.K + (1.0 - c)[:, :, None, None] * self.K2
        Rj = np.empty((q.shape[0], 3, 3, 3))
        for jt in range(3):
            Rj[:, jt] = Re[:, 3 * jt] @ Re[:, 3 * jt + 1] @ Re[:, 3 * jt + 2]
        return Rj

    @staticmethod
    def bone_rotations(Rj: np.ndarray) -> np.ndarray:
        R = np.empty_like(Rj)
        R[:, 0] = Rj[:, 0]
        R[:, 1] = Rj[:, 0] @ Rj[:, 1]
        R[:, 2] = R[:, 1] @ Rj[:, 2]
        return R

    def evaluate(self, Rj: np.ndarray, jac: bool = True) -> dict:
        """Bone rotations R (N, 3, 3, 3), joint centres O (N, 3, 3), landmarks X (N, M, 3),
        contact points P (N, 2, 3) and functions F (N, 2); with ``jac`` also J (N, M, 3, 9)
        and A (N, 2, 9), the derivatives with respect to the 9 increments."""
        n = Rj.shape[0]
        R = self.bone_rotations(Rj)
        O = np.empty((n, 3, 3))
        O[:, 0] = self.loc[0]
        O[:, 1] = O[:, 0] + R[:, 0] @ self.loc[1]  # a joint centre is fixed in the parent bone
        O[:, 2] = O[:, 1] + R[:, 1] @ self.loc[2]
        X = self.points_of(R, O)
        P = O[:, 1, None, :] + self.contact @ np.swapaxes(R[:, 1], 1, 2)
        u = (P - self.centre) / self.radii
        out = dict(R=R, O=O, X=X, P=P, F=np.sum(u * u, axis=-1) - 1.0)
        if not jac:
            return out
        # increment a of joint J turns everything distal about the bone's own axis a, R_J e_a,
        # through the joint centre: dx/d delta = w x (x - o_J)
        om = R.transpose(0, 1, 3, 2)  # (N, joint, axis, xyz): the columns of each bone's rotation
        D = (X[:, None] - O[:, :, None]) * self.moves3[None, :, :, None]  # (N, 3, M, 3)
        DP = P[:, None] - O[:, :2, None]  # (N, 2, 2, 3): the contact points from SC and from AC
        C = _cross(om[:, :, :, None, :], D[:, :, None]).reshape(n, 9, -1, 3)
        Cp = np.zeros((n, 9, 2, 3))
        Cp[:, :6] = _cross(om[:, :2, :, None, :], DP[:, :, None]).reshape(n, 6, 2, 3)
        gF = 2.0 * (P - self.centre) / self.radii ** 2  # dF/dp
        A = np.sum(gF[:, None] * Cp, axis=-1).transpose(0, 2, 1)  # (N, 2, 9)
        out.update(J=C.transpose(0, 2, 3, 1), A=A, omega=om.reshape(n, 9, 3), C=C, Cp=Cp, D=D, DP=DP, gF=gF)
        return out

    def points_of(self, R: np.ndarray, O: np.ndarray) -> np.ndarray:
        """Landmarks (N, M, 3) in the thorax frame: x = o_b + R_b p, bone by bone."""
        X = np.empty((R.shape[0], len(self.points), 3))
        for b in range(3):
            k = self.point_bone == b
            if k.any():
                X[:, k] = O[:, b, None, :] + self.points[k] @ np.swapaxes(R[:, b], 1, 2)
        return X

    def contact_functions(self, Rj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F (N, 2) and A (N, 2, 9) of the contact points alone (for the restoration)."""
        Rc = Rj[:, 0]
        Rs = Rc @ Rj[:, 1]
        o_ac = self.loc[0] + Rc @ self.loc[1]
        P = o_ac[:, None, :] + self.contact @ np.swapaxes(Rs, 1, 2)
        u = (P - self.centre) / self.radii
        F = np.sum(u * u, axis=-1) - 1.0
        gF = 2.0 * u / self.radii
        om = np.concatenate([Rc.transpose(0, 2, 1), Rs.transpose(0, 2, 1)], axis=1)  # (N, 6, 3)
        o = np.concatenate([np.broadcast_to(self.loc[0], (len(Rj), 3, 3)),
                            np.repeat(o_ac[:, None, :], 3, axis=1)], axis=1)
        Cp = _cross(om[:, :, None, :], P[:, None, :, :] - o[:, :, None, :])  # (N, 6, 2, 3)
        A = np.zeros((len(Rj), 2, 9))
        A[:, :, :6] = np.sum(gF[:, None] * Cp, axis=-1).transpose(0, 2, 1)
        return F, A

    def second_order(self, ev: dict, S: np.ndarray, lam: np.ndarray) -> np.ndarray:
        r"""(N, 9, 9): sum_k S_k . d2x_k/d delta^2 + sum_j lam_j d2F_j/d delta^2, the curvature
        terms of the Lagrangian's Hessian (``S`` (N, M, 3) weighted residuals, ``lam`` (N, 2)).

        With :math:`c_j = w_j \times (x - o_j)`: for increment i of a joint proximal to j's,
        :math:`\partial^2 x / \partial\delta_i \partial\delta_j = w_i \times c_j` (both
        :math:`w_j` and :math:`x - o_j` turn about :math:`w_i`); within one joint, the
        second derivative of :math:`\exp` at 0 gives the symmetric
        :math:`\tfrac12 (w_i \times c_j + w_j \times c_i)`. Then
        :math:`S \cdot (w_i \times c_j) = w_i \cdot (c_j \times S)`.
        """
        om, Cp, gF, D, DP = ev["omega"], ev["Cp"], ev["gF"], ev["D"], ev["DP"]
        n = om.shape[0]
        # V_j = sum_k (w_j x d_Jk) x S_k = (M_J - tr(M_J) I) w_j, M_J = sum_k d_Jk S_k^T
        # (d_Jk = x_k - o_J); likewise for the contact points with lam_p dF/dp
        Mj = np.swapaxes(D, 2, 3) @ S[:, None]  # (N, 3, 3, 3): sum over k of d S^T
        Mj[:, :2] += np.swapaxes(DP, 2, 3) @ (lam[:, :, None] * gF)[:, None]
        Mj = Mj - np.trace(Mj, axis1=2, axis2=3)[:, :, None, None] * np.eye(3)
        V = (om.reshape(n, 3, 3, 3) @ np.swapaxes(Mj, 2, 3)).reshape(n, 9, 3)  # rows (M_J w)^T
        T = om @ np.swapaxes(V, 1, 2)  # T_ij = w_i . V_j
        Tt = T.transpose(0, 2, 1)
        H = np.where(self.proximal, T, 0.0) + np.where(self.proximal.T, Tt, 0.0)
        H = H + np.where(self.same_joint, 0.5 * (T + Tt), 0.0)
        # the quadratic part of F: J_p^T (2 / r^2) J_p per contact point, times lambda
        Jp = Cp.transpose(0, 2, 3, 1)  # (N, 2, 3, 9)
        Jq = (Jp * (2.0 / self.radii ** 2)[:, None] * lam[:, :, None, None]).reshape(n, 6, 9)
        H += np.swapaxes(Jq, 1, 2) @ Jp.reshape(n, 6, 9)
        return H


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (broadcast), without np.cross's axis handling."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _exp(d: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors d (..., 3)."""
    th = np.linalg.norm(d, axis=-1)
    K = np.zeros(d.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -d[..., 2], d[..., 1], -d[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = d[..., 2], -d[..., 1], d[..., 0]
    small = th < 1e-6
    ts = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th ** 2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(ts)) / ts ** 2)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def _chain(model, landmarks: Mapping | None = None) -> _Chain:
    if landmarks:
        return _Chain(model, landmarks)
    from .model.evaluator import evaluator_of

    return evaluator_of(model).cached(("ik_chain",), lambda: _Chain(model))


def model_landmarks(model, q) -> dict[str, np.ndarray]:
    """The model's markers (:data:`FITTED_LANDMARKS`: its landmarks, or its placed markers
    where its file has ``[markers]``) in the thorax frame at coordinates ``q`` (9,) or (N, 9):
    name -> (N, 3) m. The thorax's landmarks are constant."""
    q = np.atleast_2d(np.asarray(q, float))
    ch = _chain(model)
    X = ch.evaluate(ch.joint_rotations(q), jac=False)["X"]
    out = {n: X[:, k].copy() for k, n in enumerate(FITTED_LANDMARKS)}
    for n, p in ch.thorax.items():
        out[n] = np.broadcast_to(p, (q.shape[0], 3)).copy()
    return out


# --------------------------------------------------------------------------- rotations -> coordinates
def _wrap_near(a: np.ndarray, centre: np.ndarray) -> np.ndarray:
    return centre + (a - centre + np.pi) % (2 * np.pi) - np.pi


def coordinates_from_rotations(model, R: np.ndarray) -> np.ndarray:
    """The model coordinates (N, 9) of bone rotations ``R`` (N, 3, 3, 3) (clavicle, scapula,
    humerus to thorax, as :class:`musclefit.statics.Frames`).

    Each joint's rotation (clavicle in thorax, scapula in clavicle, humerus in scapula) is
    decomposed into its three rotations about moving axes; of the two solutions
    :math:`(\\theta_1, \\theta_2, \\theta_3)` and :math:`(\\theta_1 + \\pi, \\theta_2', \\theta_3 + \\pi)`
    the one inside the model's coordinate ranges (else the nearer to them, then to the
    reference posture) is kept, every angle within :math:`\\pm\\pi` of its range's middle.
    At gimbal lock (GH_z = 0) the third angle is 0.
    """
    from .spatial import davenport

    R = np.asarray(R, float)
    if R.ndim == 3:
        R = R[None]
    ch = _chain(model)
    n = R.shape[0]
    rel = [R[:, 0], np.einsum("nji,njk->nik", R[:, 0], R[:, 1]), np.einsum("nji,njk->nik", R[:, 1], R[:, 2])]
    q = np.empty((n, 9))
    for jt in range(3):
        axes = ch.axes[3 * jt:3 * jt + 3]
        sl = slice(3 * jt, 3 * jt + 3)
        lo, hi = ch.ranges[sl, 0], ch.ranges[sl, 1]
        mid = 0.5 * (lo + hi)
        a = davenport(rel[jt], axes)
        cands = []
        for alt in (a, a + np.array([np.pi, 0.0, np.pi])):
            # the second angle of the other solution: whichever of -t2 and pi - t2 (mod the
            # sequence's geometry) reproduces the rotation
            for t2 in ((alt[:, 1],) if alt is a else (-a[:, 1], np.pi - a[:, 1])):
                c = np.column_stack([alt[:, 0], t2, alt[:, 2]])
                cands.append(_wrap_near(c, mid))
        best = None
        target = rel[jt]
        for c in cands:
            Rc = _joint_rotation(ch, jt, c)
            err = np.abs(Rc - target).reshape(n, -1).max(axis=1)
            out_of_range = np.sum(np.maximum(lo - c, 0) + np.maximum(c - hi, 0), axis=1)
            dist = np.sum(np.abs(c - ch.reference[sl]), axis=1)
            score = np.where(err < 1e-6, out_of_range * 1e3 + dist, np.inf)
            if best is None:
                best, best_score = c.copy(), score
            else:
                better = score < best_score
                best[better], best_score = c[better], np.minimum(score, best_score)
        q[:, sl] = best
    return q


def _joint_rotation(ch: _Chain, jt: int, angles: np.ndarray) -> np.ndarray:
    out = np.broadcast_to(np.eye(3), (angles.shape[0], 3, 3))
    for k in range(3):
        j = 3 * jt + k
        s, c = np.sin(angles[:, k]), np.cos(angles[:, k])
        out = out @ (np.eye(3) + s[:, None, None] * ch.K[j] + (1 - c)[:, None, None] * ch.K2[j])
    return out


# --------------------------------------------------------------------------- the start
def _kabsch(model_pts: np.ndarray, meas: np.ndarray, w: np.ndarray, centred: bool = True):
    """Rotation (N, 3, 3) and translation (N, 3) with meas ~ t + R model_pts, weighted least
    squares (``w`` (N, K), 0 for a missing point); ``centred=False`` fits directions only."""
    ws = np.maximum(w.sum(axis=1), 1e-300)[:, None]
    if centred:
        cm = np.einsum("nk,ka->na", w, model_pts) / ws
        cd = np.einsum("nk,nka->na", w, meas) / ws
        a = model_pts[None] - cm[:, None]
        b = meas - cd[:, None]
    else:
        a = np.broadcast_to(model_pts, meas.shape)
        b = meas
    B = np.einsum("nk,nki,nkj->nij", w, b, a)
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones((len(d), 3))
    D[:, 2] = d
    Rm = np.einsum("nij,nj,njk->nik", U, D, Vt)
    t = cd - np.einsum("nij,nj->ni", Rm, cm) if centred else None
    return Rm, t


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The least rotation (N, 3, 3) taking unit directions a (N, 3) onto b (N, 3)."""
    v = _cross(a, b)
    s = np.linalg.norm(v, axis=1)
    c = np.sum(a * b, axis=1)
    K = np.zeros((len(a), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    ss = np.where(s > 1e-12, s, 1.0)
    # (1 - cos) / sin^2 = 1 / (1 + cos), its limit 1/2 at no rotation
    f = np.where(s > 1e-12, (1 - c) / ss ** 2, 0.5)
    return np.eye(3) + K + f[:, None, None] * (K @ K)


def _direct_start(ch: _Chain, meas: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Joint rotations (N, 3, 3, 3) straight from the landmarks (see the module docstring);
    meaningful where the frame has three scapula and two humeral landmarks."""
    idx = {n: k for k, n in enumerate(FITTED_LANDMARKS)}
    n = meas.shape[0]
    present = (w > 0).astype(float)
    sca = list(ch.scapula_like)
    Rs, o_ac = _kabsch(np.array([ch.scapula_like[k] for k in sca]), meas[:, sca], present[:, sca])  # origin: AC
    o_gh = o_ac + Rs @ ch.loc[2]
    # directions from the GH centre (the humerus's origin, where the scapula fit puts it) to
    # the humeral landmarks
    hum = [idx[x] for x in HUMERUS_NEEDS]
    Rh, _ = _kabsch(ch.points[hum], meas[:, hum] - o_gh[:, None, :], present[:, hum], centred=False)
    # clavicle: the least rotation from the reference posture that aims SC -> AC at that AC
    # centre (its twist about that line is what no scapula landmark sees)
    Rc_ref = ch.clavicle_ref
    a = Rc_ref @ ch.loc[1]
    b = o_ac - ch.loc[0]
    Rc = _rotation_between(np.broadcast_to(a / np.linalg.norm(a), (n, 3)),
                           b / np.linalg.norm(b, axis=1)[:, None]) @ Rc_ref
    Rj = np.empty((n, 3, 3, 3))
    Rj[:, 0] = Rc
    Rj[:, 1] = np.einsum("nji,njk->nik", Rc, Rs)
    Rj[:, 2] = np.einsum("nji,njk->nik", Rs, Rh)
    bad = ~np.all(np.isfinite(Rj.reshape(n, -1)), axis=1)
    Rj[bad] = ch.joint_rotations(ch.reference[None])[0]
    return Rj


def _fill_from_neighbours(q: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Rows not ``ok`` take the nearest ok row before them (else after them)."""
    if ok.all() or not ok.any():
        return q
    i = np.arange(len(ok))
    prev = np.maximum.accumulate(np.where(ok, i, -1))
    nxt = np.minimum.accumulate(np.where(ok, i, len(ok))[::-1])[::-1]
    src = np.where(prev >= 0, prev, nxt)
    return q[src]


# --------------------------------------------------------------------------- the solver
@dataclass
class _Solved:
    Rj: np.ndarray  # joint rotations (N, 3, 3, 3)
    iterations: np.ndarray
    converged: np.ndarray
    cost: np.ndarray  # 0.5 sum w |r|^2 at the solution (without the Tikhonov term)


def _tikhonov(Rj0: np.ndarray, Rj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r""":math:`\tfrac12 \sum_J (3 - \mathrm{tr}\, D_J)` with :math:`D_J = R_{0,J}^T R_J`, which
    is :math:`\sum_J (1 - \cos\theta_J) \approx \tfrac12 \sum_J \theta_J^2` (:math:`\theta_J`
    each joint's angle from the start), and its gradient with respect to the increments,
    :math:`\tfrac12 \mathrm{vee}(D_J - D_J^T) = \sin\theta_J\, u_J`."""
    D = np.swapaxes(Rj0, -1, -2) @ Rj
    val = 0.5 * (9.0 - np.trace(D, axis1=-2, axis2=-1).sum(axis=1))
    grad = 0.5 * np.stack([D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]],
                          axis=-1)
    return val, grad.reshape(len(Rj), 9)


def _costs(ev: dict, meas: np.ndarray, w: np.ndarray, Rj, Rj0, rho) -> tuple[np.ndarray, np.ndarray]:
    """(data + Tikhonov, data): 0.5 sum_k w_k |x_k - m_k|^2 + rho * :func:`_tikhonov`."""
    r = ev["X"] - meas
    data = 0.5 * np.sum(w * np.sum(r * r, axis=-1), axis=1)
    if rho == 0:
        return data, data
    return data + rho * _tikhonov(Rj0, Rj)[0], data


def _step(Rj: np.ndarray, d: np.ndarray) -> np.ndarray:
    """R_J exp([d_J]x) for every joint (d (N, 9))."""
    return Rj @ _exp(d.reshape(-1, 3, 3))


def _positive_definite(H: np.ndarray) -> np.ndarray:
    """Per matrix of the stack, whether it is positive definite (one Cholesky of the whole
    stack when all are, the eigenvalues otherwise)."""
    try:
        np.linalg.cholesky(H)
        return np.ones(len(H), dtype=bool)
    except np.linalg.LinAlgError:
        return np.linalg.eigvalsh(H)[:, 0] > 0


def _untwist(ch: _Chain, Rj: np.ndarray, free: np.ndarray) -> np.ndarray:
    r"""Where ``free``: the clavicle replaced by the least rotation of the reference posture's
    clavicle that aims it at the same AC centre, :math:`R_c' = R_{min}(R_{c,ref}\, a 	o R_c\, a)
    R_{c,ref}`, and the AC joint turned by as much the other way, :math:`R_{AC}' = R_c'^T R_c
    R_{AC}`: the scapula, the humerus and every landmark stay where they are, and the clavicle's
    twist, which no landmark sees, does not depend on the start or the path."""
    if not np.any(free):
        return Rj
    Rj = Rj.copy()
    k = np.flatnonzero(free)
    Rc = Rj[k, 0]
    a = ch.twist_axis
    Rn = _rotation_between(np.broadcast_to(ch.clavicle_ref @ a, (len(k), 3)), Rc @ a) @ ch.clavicle_ref
    Rj[k, 1] = np.swapaxes(Rn, 1, 2) @ Rc @ Rj[k, 1]
    Rj[k, 0] = Rn
    return Rj


def _restore(ch: _Chain, Rj: np.ndarray, tol: float, iters: int = 8) -> np.ndarray:
    r"""Back onto the constraints: minimum-norm Newton steps
    :math:`\delta = -A^T (A A^T)^{-1} F` until :math:`|F| <` ``tol``."""
    Rj = Rj.copy()
    todo = np.arange(len(Rj))
    for _ in range(iters):
        F, A = ch.contact_functions(Rj[todo])
        far = np.abs(F).max(axis=1) >= tol
        todo, F, A = todo[far], F[far], A[far]
        if todo.size == 0:
            break
        At = A.transpose(0, 2, 1)
        d = -(At @ np.linalg.solve(A @ At, F[..., None]))[..., 0]
        Rj[todo] = _step(Rj[todo], d)
    return Rj


def _solve(ch: _Chain, meas: np.ndarray, w: np.ndarray, Rj_start: np.ndarray, Rj0: np.ndarray, *, rho: float,
           max_iter: int, step_tol: float, constraint_tol: float, newton: bool = True) -> _Solved:
    """The SQP iterations of every frame at once (see the module docstring).

    Every iterate is first put back on the constraints (:func:`_restore`), so the line
    search compares feasible postures by the objective alone (no merit function, whose
    penalty on the steps' second-order constraint violation would cut the steps short:
    the Maratos effect). Newton steps (the Lagrangian's exact Hessian, multipliers by
    least squares) where that Hessian is positive definite with margin, Gauss-Newton
    steps elsewhere.
    """
    n = Rj_start.shape[0]
    # without a clavicle landmark the clavicle's twist about its SC-AC line moves nothing
    # measured: that direction is taken out of the steps, and the twist is held at the least
    # rotation from the reference posture's clavicle (path-independent; see _untwist)
    free = ~np.any(w[:, ch.point_bone == 0] > 0, axis=1)
    Rj = _restore(ch, _untwist(ch, Rj_start, free), constraint_tol)
    its = np.zeros(n, dtype=int)
    conv = np.zeros(n, dtype=bool)
    active = np.arange(n)
    eye9 = np.eye(9)
    gauss_newton = np.zeros(n, dtype=bool)  # frames whose Newton step the line search refused
    for _ in range(max_iter):
        if active.size == 0:
            break
        Ra, ma, wa, R0a, fa = Rj[active], meas[active], w[active], Rj0[active], free[active]
        m = len(active)
        ev = ch.evaluate(Ra)
        J, A, F = ev["J"], ev["A"], ev["F"]
        S = wa[:, :, None] * (ev["X"] - ma)
        Jf = J.reshape(m, -1, 9)
        H = np.swapaxes(Jf * np.repeat(wa, 3, axis=1)[:, :, None], 1, 2) @ Jf + rho * eye9
        g = (S.reshape(m, 1, -1) @ Jf)[:, 0]
        if rho:
            g = g + rho * _tikhonov(R0a, Ra)[1]
        At = A.transpose(0, 2, 1)
        # the twist direction u = (a, -R_AC^T a, 0) in increments (a: SC -> AC in the
        # clavicle's frame): a row u . dq = 0 where the twist is free, a void row elsewhere
        u = np.zeros((m, 9))
        u[:, :3] = ch.twist_axis
        u[:, 3:6] = -np.einsum("nba,b->na", Ra[:, 1], ch.twist_axis)
        u *= fa[:, None] / np.sqrt(2.0)
        G = np.concatenate([A, u[:, None, :]], axis=1)  # (m, 3, 9)
        if newton:
            lam0 = -np.linalg.solve(A @ At, A @ g[..., None])[..., 0]  # min |g + A^T lam|
            Hx = H + ch.second_order(ev, S, lam0)
            # Newton where the exact Hessian is positive definite on the tangent space of the
            # constraints (iterates are feasible, so that makes the step a descent direction);
            # Gauss-Newton, positive definite by construction, elsewhere. Tested on
            # Hx + sigma G^T G, positive definite for a large sigma exactly when the reduced
            # Hessian is (Finsler's lemma), which leaves the KKT step unchanged
            Gt = G.transpose(0, 2, 1)
            sigma = 1e3 * np.trace(H, axis1=1, axis2=2) / np.maximum(np.sum(G * G, axis=(1, 2)), 1e-300)
            ex = _positive_definite(Hx + sigma[:, None, None] * (Gt @ G)) & ~gauss_newton[active]
            H = np.where(ex[:, None, None], Hx, H)
        Kk = np.zeros((m, 12, 12))
        Kk[:, :9, :9] = H
        Kk[:, :9, 9:] = G.transpose(0, 2, 1)
        Kk[:, 9:, :9] = G
        Kk[:, 11, 11] = np.where(fa, 0.0, 1.0)  # the void row: its multiplier is 0
        rhs = np.concatenate([-g, -F, np.zeros((m, 1))], axis=1)
        try:
            sol = np.linalg.solve(Kk, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            # a singular KKT matrix (the two contact normals parallel): least squares, frame by frame
            sol = np.stack([np.linalg.lstsq(Kk[i], rhs[i], rcond=None)[0] for i in range(m)])
        dq = sol[:, :9]
        # at most MAX_TURN rad a joint a step: a Newton step along a weakly determined rotation
        # (the humerus's axial one rests on EL alone) must not leap into another basin
        big = np.abs(dq).reshape(m, 3, 3).max(axis=2).max(axis=1)
        dq = dq * np.minimum(1.0, MAX_TURN / np.maximum(big, 1e-300))[:, None]
        f0 = _costs(ev, ma, wa, Ra, R0a, rho)[0]
        slope = np.sum(g * dq, axis=1)
        alpha = np.ones(m)
        accepted = np.zeros(m, dtype=bool)
        Rn = _restore(ch, _untwist(ch, _step(Ra, dq), fa), constraint_tol)
        todo = np.arange(m)
        for _ls in range(30):
            evt = ch.evaluate(Rn[todo], jac=False)
            f = _costs(evt, ma[todo], wa[todo], Rn[todo], R0a[todo], rho)[0]
            # Armijo; a step that changes f by no more than rounding is taken too (near the
            # solution f cannot decrease measurably)
            good = (f <= f0[todo] + 1e-4 * alpha[todo] * np.minimum(slope[todo], 0.0)) | (
                np.abs(f - f0[todo]) <= 1e-14 * np.maximum(np.abs(f0[todo]), 1e-30))
            accepted[todo[good]] = True
            todo = todo[~good]
            if todo.size == 0:
                break
            alpha[todo] *= 0.5
            Rn[todo] = _restore(ch, _untwist(ch, _step(Ra[todo], alpha[todo, None] * dq[todo]), fa[todo]),
                                constraint_tol)
        # how far the full step would move the landmarks and the contact points (m)
        moved = np.maximum(np.abs(Jf @ dq[:, :, None]).max(axis=(1, 2)),
                           np.abs(np.sum(ev["Cp"] * dq[:, :, None, None], axis=1)).max(axis=(1, 2)))
        Rj[active] = np.where(accepted[:, None, None, None], Rn, Ra)
        its[active] += 1
        # converged: the step moves no landmark by more than step_tol, or what it would gain
        # is below what f resolves (the Tikhonov term's own pull, ~1e-8 m, cannot be verified)
        done = accepted & ((moved < step_tol) | (np.abs(slope) <= 1e-12 * f0))
        # a refused step: at rounding level if it was tiny (converged), else Gauss-Newton from now
        stuck = ~accepted & (moved < 1e3 * step_tol)
        gauss_newton[active[~accepted]] = True
        conv[active[done | stuck]] = True
        active = active[~(done | stuck)]
    ev = ch.evaluate(Rj, jac=False)
    return _Solved(Rj, its, conv, _costs(ev, meas, w, Rj, Rj0, 0.0)[1])


# --------------------------------------------------------------------------- results
class FlaggedFrames:
    """What an IK result says of its flagged frames (this module's and :mod:`musclefit.ik_osim`'s):
    needs ``source``, ``n_frames``, ``rows`` (file lines or None), ``flagged`` and ``note``."""

    _check_verb = "cannot fit"
    _check_advice = ("; check those frames for swapped, mislabelled or missing markers, give the worst marker a "
                     "lower weight, or raise threshold_m if a larger RMS is expected for this subject")

    def where(self, i: int) -> str:
        """'line L (frame i)' of a file, 'frame i' of in-memory landmarks (0-based i)."""
        if self.rows is not None:
            return f"line {int(self.rows[i])} (frame {i})"
        return f"frame {i}"

    def _flagged_line(self) -> list[str]:
        """The summary's line on the flagged frames (none when there are none)."""
        nf = int(self.flagged.sum())
        if not nf:
            return []
        first = np.flatnonzero(self.flagged)[:3]
        return [f"{nf} frame(s) flagged: " + "; ".join(f"{self.where(i)}: {self.note[i]}" for i in first)
                + (" ..." if nf > 3 else "")]

    def check(self):
        """Raise :class:`MotionDataError` naming the flagged frames; return self if none."""
        bad = np.flatnonzero(self.flagged)
        if bad.size == 0:
            return self
        shown = "; ".join(f"{self.where(i)}: {self.note[i]}" for i in bad[:5])
        more = f" (and {bad.size - 5} more)" if bad.size > 5 else ""
        raise MotionDataError(f"{self.source}: inverse kinematics {self._check_verb} {bad.size} of {self.n_frames} "
                              f"frames: {shown}{more}{self._check_advice}")


@dataclass(frozen=True, eq=False)
class IKResult(FlaggedFrames):
    """Inverse kinematics of a motion: coordinates, rotations, residuals, contact gaps.

    Attributes
    ----------
    coordinates : ndarray (N, 9)
        Model coordinates (rad), ``coordinate_names`` order.
    coordinate_names : tuple of str
    rotations : ndarray (N, 3, 3, 3)
        Clavicle, scapula, humerus to thorax (model frames), as ``Frames.R``.
    markers : tuple of str
        The fitted landmarks (columns of ``marker_errors``).
    marker_errors : ndarray (N, M)
        Distance (m) of each model landmark from the measured one; NaN where the landmark
        was missing or had weight 0 in that frame.
    rms, max_error : ndarray (N,)
        Per frame, as OpenSim's InverseKinematicsTool reports them: the root mean square of
        the distances of the markers in use (weight > 0, present) and the largest (m).
    max_marker : ndarray (N,) of str
        The landmark of ``max_error``.
    flagged : ndarray (N,) of bool
        ``status != "ok"``.
    status : ndarray (N,) of str
        The gravest of: ``too few markers`` (the frame lacks what a bone needs; the rotations
        its landmarks leave free are its neighbour's), ``not converged``, ``jump`` (a bone
        turns by more than :data:`JUMP_DEG` from the previous frame, and much more than
        around it: the fit went over to another posture, of two that fit about equally well,
        or because a marker is off), ``rms`` (marker RMS above
        ``threshold_m``); ``ok``.
    note : ndarray (N,) of str
        Every reason a frame is flagged, with its numbers (empty when ok).
    contact_gaps : ndarray (N, 2)
        Distances (m) of TS and AI from the thorax ellipsoid after the fit, positive outside
        (:func:`musclefit.kinematics.contact_distances`).
    jump_deg : ndarray (N,)
        The largest rotation of a bone since the previous frame (deg; 0 for the first).
    iterations : ndarray (N,) of int
        Iterations of every solve of the frame (first fit and retries).
    converged : ndarray (N,) of bool
    start_rotations : ndarray (N, 3, 3, 3)
        The bone rotations each frame started from (:func:`coordinates_from_rotations` gives
        their coordinates).
    thorax_errors : dict name -> ndarray (N,)
        Distances (m) of the measured thorax landmarks from the model's (constant in q).
    time, rows : ndarray (N,)
        Time (s) and the 1-based file line of each frame (None for in-memory landmarks).
    source : str
    threshold_m : float
    weights : dict name -> ndarray (N,)
        The weights used (0 where missing).
    wall_time_s : float
        Time of the fit (starts, iterations, retries, residuals).
    placement : MarkerPlacement or None
        The marker placement whose markers were fitted (None: the model's own markers).
    """

    coordinates: np.ndarray
    coordinate_names: tuple
    rotations: np.ndarray
    markers: tuple
    marker_errors: np.ndarray
    rms: np.ndarray
    max_error: np.ndarray
    max_marker: np.ndarray
    flagged: np.ndarray
    status: np.ndarray
    note: np.ndarray
    contact_gaps: np.ndarray
    jump_deg: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    start_rotations: np.ndarray
    thorax_errors: dict
    time: np.ndarray
    rows: np.ndarray | None
    source: str
    threshold_m: float
    weights: dict = field(repr=False)
    wall_time_s: float = 0.0
    placement: "MarkerPlacement | None" = None

    def __repr__(self) -> str:
        return (f"<IKResult {self.source}: {self.n_frames} frames, marker RMS median "
                f"{np.nanmedian(self.rms) * 1e3:.1f} mm (max {np.nanmax(self.rms) * 1e3:.1f} mm), "
                f"{int(self.flagged.sum())} flagged, contact gap max {np.abs(self.contact_gaps).max():.1e} m>")

    @property
    def n_frames(self) -> int:
        return self.coordinates.shape[0]

    def table(self):
        """One row per frame: time, the coordinates (rad), ``ik.rms``, ``ik.max`` (m),
        ``ik.max_marker``, ``ik.flagged``, ``ik.status``, ``ik.jump_deg``, ``ik.iterations``,
        ``ik.error.<landmark>`` (m), ``st.ts.gap``, ``st.ai.gap`` (m), ``ik.note`` (a pandas
        table of :meth:`columns`)."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def columns(self) -> dict:
        """The columns of :meth:`table` as numpy arrays, in its order (no pandas)."""
        cols = {"time": self.time}
        for k, c in enumerate(self.coordinate_names):
            cols[c] = self.coordinates[:, k]
        cols.update({"ik.rms": self.rms, "ik.max": self.max_error, "ik.max_marker": self.max_marker,
                     "ik.flagged": self.flagged, "ik.status": self.status, "ik.jump_deg": self.jump_deg,
                     "ik.iterations": self.iterations})
        for k, mk in enumerate(self.markers):
            cols[f"ik.error.{mk}"] = self.marker_errors[:, k]
        cols["st.ts.gap"] = self.contact_gaps[:, 0]
        cols["st.ai.gap"] = self.contact_gaps[:, 1]
        cols["ik.note"] = self.note
        return cols

    def summary(self) -> str:
        """A few lines for a terminal."""
        lines = [f"inverse kinematics: {self.n_frames} frames of {self.source}; markers fitted: {', '.join(self.markers)}",
                 f"marker RMS per frame: median {np.nanmedian(self.rms) * 1e3:.1f} mm, 95th percentile "
                 f"{np.nanpercentile(self.rms, 95) * 1e3:.1f} mm, max {np.nanmax(self.rms) * 1e3:.1f} mm; largest "
                 f"marker error {np.nanmax(self.max_error) * 1e3:.1f} mm",
                 f"contact gaps after the fit: max |gap| {np.abs(self.contact_gaps).max():.1e} m; iterations: "
                 f"median {int(np.median(self.iterations))}, max {int(self.iterations.max())}"]
        if self.placement is not None:
            lines.append(self.placement.summary())
        return "\n".join(lines + self._flagged_line())


# --------------------------------------------------------------------------- input checks
def _median_spread(pos: Mapping[str, np.ndarray], max_frames: int = 200) -> float:
    """Median over frames of the median pairwise distance between landmarks (NaN ignored)."""
    names = list(pos)
    if len(names) < 2:
        return float("nan")
    P = np.stack([np.asarray(pos[k], float) for k in names], axis=1)  # (N, K, 3)
    step = max(1, P.shape[0] // max_frames)
    P = P[::step]
    i, j = np.triu_indices(len(names), 1)
    d = np.linalg.norm(P[:, i] - P[:, j], axis=-1)
    d[d == 0] = np.nan  # landmarks given twice (a midpoint equal to its ends) say nothing of scale
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmedian(d))


def _unit_guess(spread_m: float, scale: float) -> tuple[str | None, float]:
    """The unit of :data:`_UNIT_SCALE` that makes the spread a shoulder's, and that spread."""
    lo, hi = TYPICAL_SPREAD_M
    for u, s in _UNIT_SCALE.items():
        v = spread_m / scale * s
        if lo <= v <= hi:
            return u, v
    return None, spread_m


def _check_spread(spread: float, source: str, units_said: str | None, scale: float, where: str = "") -> None:
    lo, hi = PLAUSIBLE_SPREAD_M
    if not math.isfinite(spread) or lo <= spread <= hi:
        return
    guess, v = _unit_guess(spread, scale)
    tl, th = TYPICAL_SPREAD_M
    if units_said is None:
        hint = (f"the numbers look like {guess} (then {v:.3g} m apart): convert them to metres"
                if guess else "no length unit makes that a shoulder's; check the data")
        raise MotionDataError(
            f"{source}: the landmarks lie a median {spread:.3g} m apart, but a shoulder's lie {tl:g} to {th:g} m "
            f"apart; inverse_kinematics takes metres, and {hint}")
    hint = (f"the distances suggest {guess} (then they lie a median {v:.3g} m apart): correct the header's "
            f"unit to {guess}, or convert the numbers to {units_said}, and read the file again"
            if guess else "no unit (mm, cm, m) makes that a shoulder's; check the file")
    raise MotionDataError(
        f"{source}: {where}the header says the unit is {units_said}, but read in {units_said} the landmarks lie a "
        f"median {spread:.3g} m apart, where a shoulder's lie {tl:g} to {th:g} m apart; {hint}")


def _weights(weights, names: list[str], n: int, source: str, what: str = "landmark",
             unknown_why: str = "that IK does not fit here; the fitted landmarks are") -> dict[str, np.ndarray]:
    """Per-frame weights (name -> (n,)) from a mapping name -> number or n numbers; 1 where not
    given. Also used by :mod:`musclefit.ik_osim` for markers."""
    out = {k: np.ones(n) for k in names}
    if weights is None:
        return out
    if not isinstance(weights, Mapping):
        raise ProblemError(f"{source}: weights must be a mapping {what} name -> weight (a number, or one per frame)")
    unknown = [k for k in weights if k not in names]
    if unknown:
        raise ProblemError(f"{source}: weights name {what}(s) {', '.join(map(repr, unknown))} {unknown_why} "
                           f"{', '.join(names)}")
    for k, v in weights.items():
        a = np.asarray(v, float)
        if a.ndim == 0:
            a = np.full(n, float(a))
        if a.shape != (n,):
            raise ProblemError(f"{source}: the weight of {what} {k!r} has shape {a.shape}; give a number or {n} "
                               "values (one per frame)")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            i = int(np.argmax(~np.isfinite(a) | (a < 0)))
            raise ProblemError(f"{source}: the weight of {what} {k!r} in frame {i} is {a[i]}; weights are finite "
                               "and >= 0")
        out[k] = a.copy()
    return out


# --------------------------------------------------------------------------- IK
def inverse_kinematics(model, landmarks: Mapping[str, np.ndarray], weights: Mapping | None = None, *,
                       threshold_m: float = 0.02, initial: np.ndarray | None = None,
                       landmark_positions: Mapping | None = None, regularisation: float = 1e-8,
                       max_iter: int = 50, step_tol: float = 1e-9, constraint_tol: float = 1e-12,
                       retry: bool = True, on_flagged: str = "flag", time: np.ndarray | None = None,
                       rows: np.ndarray | None = None, source: str = "<landmarks>",
                       placement: "MarkerPlacement | None" = None) -> IKResult:
    """Fit the model's 9 coordinates to measured landmarks with TS and AI on the thorax ellipsoid.

    Parameters
    ----------
    model : ShoulderModel
    landmarks : mapping ISB name -> ndarray (N, 3)
        Metres, in the model's thorax frame (:func:`read_landmarks` puts a file's landmarks
        there). Names of :data:`FITTED_LANDMARKS` are fitted, those of
        :data:`THORAX_LANDMARKS` compared with the model's. NaN marks a landmark missing in a
        frame: its weight is 0 there (the frame is kept).
    weights : mapping name -> float or ndarray (N,), optional
        Marker weights (default 1 for every landmark), as OpenSim's IK marker weights; one
        number, or one per frame. Weights of thorax landmarks have no effect (the thorax is
        fixed) and are accepted, so that a weight set written for OpenSim can be given.
    threshold_m : float
        A frame whose marker RMS exceeds this is flagged (status ``rms``, unless a graver one).
    initial : ndarray (9,) or (N, 9), optional
        Coordinates every frame starts from (and the Tikhonov centre), instead of the direct
        start from the landmarks and the seeding of every eighth frame; e.g. the last frame of
        a previous chunk.
    landmark_positions : mapping name -> (bone, (x, y, z)), optional
        The markers to fit in place of the model's own (the ``[markers]`` of its file, placed
        on a static trial, else its bony ``landmarks``), as OpenSim's IK fits the model's
        markers: metres in the bone's frame; e.g. :attr:`MarkerPlacement.markers`. ``ELEM``
        may be given; otherwise it is the midpoint of EL and EM.
    placement : MarkerPlacement, optional
        Where ``landmark_positions`` came from; kept in the result (``IKResult.placement``)
        for its report, not used otherwise.
    regularisation : float
        :math:`\rho` of the Tikhonov term (m^2/rad^2); see the module docstring.
    max_iter, step_tol, constraint_tol
        Iteration limit; a frame has converged when its step moves no landmark by more than
        ``step_tol`` (m) (or gains less than a relative 1e-12 of the objective), every
        iterate having :math:`|F| <` ``constraint_tol`` at both contact points (F is
        unitless, about 2 gap / radius).
    retry : bool
        Frame to frame: solve frames that did not converge, lack landmarks, jump, or exceed
        ``threshold_m`` next to frames that do not, again from their neighbours' solutions,
        keeping the lower cost (see the module docstring).
    on_flagged : {"flag", "raise"}
        ``raise``: a :class:`MotionDataError` naming the flagged frames (:meth:`IKResult.check`).
    time, rows : ndarray (N,), optional
        Time (s; default 0, 1, ...) and 1-based file lines of the frames, for the result and
        its messages.
    source : str
        Name of the data for messages.

    Returns
    -------
    IKResult

    Raises
    ------
    MotionDataError
        An unknown landmark name, shapes that disagree, a landmark missing (NaN) in every
        frame, a set lacking what the scapula (three of AA, TS, AI, AC, GH) or the humerus
        (two of EL, EM, ELEM) needs, numbers that are not metres, no frame with enough
        landmarks, or (with ``on_flagged="raise"``) frames IK cannot fit.
    ProblemError
        Bad options (weights, threshold, initial coordinates, landmark positions).
    """
    t_start = _time.perf_counter()
    if on_flagged not in ("flag", "raise"):
        raise ProblemError(f"on_flagged must be 'flag' or 'raise', got {on_flagged!r}")
    if not (isinstance(threshold_m, (int, float)) and threshold_m > 0):
        raise ProblemError(f"threshold_m must be a length > 0 (m), got {threshold_m!r}")
    pos, n = _check_landmarks(landmarks, source)
    ch = _chain(model, landmark_positions)
    fitted = [k for k in FITTED_LANDMARKS if k in pos]
    names = list(FITTED_LANDMARKS)
    sca_names = [names[k] for k in ch.scapula_like]
    sca = [k for k in sca_names if k in pos]
    hum = [k for k in HUMERUS_NEEDS if k in pos]
    if len(sca) < 3 or len(hum) < 2:
        lack = []
        if len(sca) < 3:
            lack.append(f"the scapula needs three of {', '.join(sca_names)} (given: {', '.join(sca) or 'none'})")
        if len(hum) < 2:
            lack.append(f"the humerus needs two of {', '.join(HUMERUS_NEEDS)} (given: {', '.join(hum) or 'none'})")
        raise MotionDataError(
            f"{source}: inverse kinematics cannot fit these landmarks: {'; '.join(lack)}; landmarks given: "
            f"{', '.join(pos)}. Add the missing landmarks (or map the file's names onto them), or use a girdle "
            "rhythm (--girdle rhythm) for data without the scapula")
    wts = _weights(weights, fitted, n, source)
    M = len(names)
    meas = np.zeros((n, M, 3))
    W = np.zeros((n, M))
    for k, name in enumerate(names):
        if name in pos:
            ok = np.isfinite(pos[name][:, 0])
            meas[ok, k] = pos[name][ok]
            W[:, k] = np.where(ok, wts[name], 0.0)
    # a frame needs what the start and the fit need: three scapula points, two humeral ones
    n_sca = (W[:, [names.index(x) for x in sca_names]] > 0).sum(axis=1)
    n_hum = (W[:, [names.index(x) for x in HUMERUS_NEEDS]] > 0).sum(axis=1)
    enough = (n_sca >= 3) & (n_hum >= 2)
    if not enough.any():
        raise MotionDataError(
            f"{source}: no frame has three of {', '.join(sca_names)} and two of {', '.join(HUMERUS_NEEDS)} present "
            "(not NaN) with a weight > 0; fill the gaps, or give those landmarks a weight > 0")
    if initial is not None:
        q_init = np.asarray(initial, float)
        if q_init.shape not in ((9,), (n, 9)) or not np.all(np.isfinite(q_init)):
            raise ProblemError(f"{source}: initial coordinates must be finite, of shape (9,) or ({n}, 9) "
                               f"({', '.join(model.coordinate_names)}); got shape {q_init.shape}")
        Rj_start = ch.joint_rotations(np.broadcast_to(q_init, (n, 9)).copy())
    else:
        Rj_start = _fill_from_neighbours(_direct_start(ch, meas, W), enough)
    kw = dict(rho=regularisation, max_iter=max_iter, step_tol=step_tol, constraint_tol=constraint_tol)
    # the fit carries only the landmarks some frame has
    used = np.flatnonzero(np.any(W > 0, axis=0))
    sub, meas_s, W_s = ch.subset(used), meas[:, used], W[:, used]
    if initial is None and n >= 2 * SEED_EVERY:
        # frame to frame, vectorised: every SEED_EVERY-th frame from its direct start, then the
        # others from the nearest of those frames' solutions (a few centiseconds away, so a few
        # Newton steps); the Tikhonov centre stays each frame's own direct start
        seeds = np.unique(np.r_[np.arange(0, n, SEED_EVERY), n - 1])
        s1 = _solve(sub, meas_s[seeds], W_s[seeds], Rj_start[seeds], Rj_start[seeds], **kw)
        rest = np.setdiff1d(np.arange(n), seeds)
        near = seeds[np.clip(np.searchsorted(seeds, rest - SEED_EVERY / 2), 0, len(seeds) - 1)]
        s2 = _solve(sub, meas_s[rest], W_s[rest], s1.Rj[np.searchsorted(seeds, near)], Rj_start[rest], **kw)
        Rj = np.empty_like(Rj_start)
        its = np.empty(n, dtype=int)
        conv = np.empty(n, dtype=bool)
        cost = np.empty(n)
        for k, s_ in ((seeds, s1), (rest, s2)):
            Rj[k], its[k], conv[k], cost[k] = s_.Rj, s_.iterations, s_.converged, s_.cost
    else:
        sol = _solve(sub, meas_s, W_s, Rj_start, Rj_start, **kw)
        Rj, its, conv, cost = sol.Rj, sol.iterations, sol.converged, sol.cost
    rms = _rms(sub.evaluate(Rj, jac=False)["X"], meas_s, W_s)
    if retry and n > 1:
        Rj, its, conv, cost = _retry(sub, meas_s, W_s, Rj, Rj_start, its, conv, cost, rms, enough, threshold_m, **kw)
    ev = ch.evaluate(Rj, jac=False)
    R = ev["R"]
    cols = [names.index(x) for x in fitted]
    used_w = W[:, cols] > 0
    err = np.where(used_w, np.linalg.norm(ev["X"][:, cols] - meas[:, cols], axis=-1), np.nan)
    rms = _rms(ev["X"], meas, W)
    e0 = np.where(used_w, err, -np.inf)
    imax = np.argmax(e0, axis=1)
    mx = e0[np.arange(n), imax]
    max_marker = np.array([fitted[i] for i in imax], dtype=object)
    max_marker[~np.isfinite(mx)] = ""
    mx = np.where(np.isfinite(mx), mx, np.nan)
    from .kinematics import contact_distances

    gaps = contact_distances(model, R)
    jump = np.r_[0.0, _jumps(ch, Rj)] if n > 1 else np.zeros(n)
    # one status a frame, the gravest first; the note gives every reason
    status = np.full(n, "ok", dtype=object)
    reasons = [[] for _ in range(n)]
    for i in np.flatnonzero(rms > threshold_m):
        status[i] = "rms"
        reasons[i].append(f"marker RMS {rms[i] * 1e3:.1f} mm > threshold {threshold_m * 1e3:g} mm (worst: "
                          f"{max_marker[i]} {mx[i] * 1e3:.1f} mm)")
    for i in np.flatnonzero(_jump_frames(jump[1:]) if n > 1 else np.zeros(n, dtype=bool)):
        status[i] = "jump"
        reasons[i].insert(0, f"a bone turns by {jump[i]:.0f} deg from the previous frame, unlike the frames around "
                             "it: the fit went over to another posture (two that fit about equally well, or a "
                             "marker that is off)")
    for i in np.flatnonzero(~conv):
        status[i] = "not converged"
        reasons[i].insert(0, f"no convergence in {max_iter} iterations (marker RMS {rms[i] * 1e3:.1f} mm, worst: "
                             f"{max_marker[i]} {mx[i] * 1e3:.1f} mm)")
    for i in np.flatnonzero(~enough):
        missing = [x for x in dict.fromkeys(sca_names + list(HUMERUS_NEEDS)) if x in pos and W[i, names.index(x)] == 0]
        status[i] = "too few markers"
        reasons[i] = [f"landmark(s) {', '.join(missing)} missing or of weight 0, leaving the scapula fewer than three "
                      f"of {', '.join(sca_names)} or the humerus fewer than two of {', '.join(HUMERUS_NEEDS)}; the "
                      "rotations they leave free are the neighbouring frame's"]
    note = np.array(["; ".join(r) for r in reasons], dtype=object)
    thorax_err = {k: np.linalg.norm(pos[k] - ch.thorax[k], axis=1) for k in THORAX_LANDMARKS
                  if k in pos and k in ch.thorax}
    res = IKResult(
        coordinates=coordinates_from_rotations(model, R), coordinate_names=tuple(model.coordinate_names),
        rotations=R, markers=tuple(fitted), marker_errors=err, rms=rms, max_error=mx, max_marker=max_marker,
        flagged=status != "ok", status=status, note=note, contact_gaps=gaps, jump_deg=jump, iterations=its,
        converged=conv,
        start_rotations=ch.bone_rotations(Rj_start), thorax_errors=thorax_err,
        time=np.arange(n, dtype=float) if time is None else np.asarray(time, float),
        rows=None if rows is None else np.asarray(rows), source=str(source), threshold_m=float(threshold_m),
        weights={k: np.where(np.isfinite(pos[k][:, 0]), wts[k], 0.0) for k in fitted},
        wall_time_s=_time.perf_counter() - t_start, placement=placement)
    if on_flagged == "raise":
        res.check()
    return res


def _check_landmarks(landmarks, source: str) -> tuple[dict, int]:
    """The landmarks as float arrays (N, 3) (a frame with any coordinate NaN is missing),
    checked: names, shapes, not NaN everywhere, metres."""
    if not isinstance(landmarks, Mapping) or not landmarks:
        raise MotionDataError(f"{source}: no landmarks given; give a mapping ISB name -> (N, 3) array in metres")
    known = FITTED_LANDMARKS + THORAX_LANDMARKS
    unknown = [k for k in landmarks if k not in known]
    if unknown:
        raise MotionDataError(
            f"{source}: unknown landmark name(s) {', '.join(map(repr, unknown))}; inverse kinematics takes the ISB "
            f"names {', '.join(known)} (musclefit.motion.trc maps a file's names onto them)")
    pos = {}
    n = None
    for k, v in landmarks.items():
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            raise MotionDataError(f"{source}: landmark {k!r} is not numeric; give (N, 3) positions in metres") from None
        if a.shape == (3,):
            a = a[None]
        if a.ndim != 2 or a.shape[1] != 3:
            raise MotionDataError(f"{source}: landmark {k!r} has shape {a.shape}; give (N, 3) positions in metres")
        if n is None:
            n = a.shape[0]
        elif a.shape[0] != n:
            raise MotionDataError(f"{source}: landmark {k!r} has {a.shape[0]} frames, the others {n}; give every "
                                  "landmark for the same frames")
        if n == 0:
            raise MotionDataError(f"{source}: the landmarks have no frames")
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.all():
            raise MotionDataError(f"{source}: landmark {k!r} is missing (NaN) in every frame; leave it out, or "
                                  "fill its gaps")
        a[bad] = np.nan
        pos[k] = a
    _check_spread(_median_spread(pos), source, None, 1.0)
    return pos, n


def _rms(X: np.ndarray, meas: np.ndarray, W: np.ndarray) -> np.ndarray:
    used = W > 0
    d2 = np.where(used, np.sum((X - meas) ** 2, axis=-1), 0.0)
    cnt = np.maximum(used.sum(axis=1), 1)
    return np.sqrt(d2.sum(axis=1) / cnt)


def _jumps(ch: _Chain, Rj: np.ndarray) -> np.ndarray:
    """(N - 1,) the largest rotation (deg) of a bone between consecutive frames."""
    R = ch.bone_rotations(Rj)
    c = (np.trace(np.swapaxes(R[:-1], -1, -2) @ R[1:], axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0))).max(axis=1)


def _jump_frames(jumps: np.ndarray) -> np.ndarray:
    """(N,) frames where the fit jumps: an interval whose rotation exceeds JUMP_DEG and
    JUMP_RATIO times the median of the three intervals on either side (a fast movement turns
    its neighbours' intervals as much; a change of basin does not) flags its second frame,
    unless that frame's first interval was already the way out of a one-frame spike."""
    n = len(jumps) + 1
    big = np.zeros(n - 1, dtype=bool)
    for i in np.flatnonzero(jumps > JUMP_DEG):
        around = np.r_[jumps[max(i - 3, 0):i], jumps[i + 1:i + 4]]
        big[i] = around.size == 0 or jumps[i] > JUMP_RATIO * np.median(around)
    out = np.zeros(n, dtype=bool)
    skip = -1
    for i in np.flatnonzero(big):
        if i == skip:
            continue
        out[i + 1] = True
        if i + 1 < n - 1 and big[i + 1]:
            skip = i + 1  # a spike: frame i + 1 is the odd one, frame i + 2 is back
    return out


def _retry(ch, meas, W, Rj, Rj0, its, conv, cost, rms, enough, threshold_m, **kw):
    """Frame to frame: frames that did not converge, have too few landmarks, sit where the
    posture jumps by more than JUMP_DEG between consecutive frames (a fit in another basin:
    the scapula can sit in more than one place on the ellipsoid that fits about as well), or
    exceed the threshold next to a frame that does not, are solved again from the previous
    and from the next frame's solution, with the SEED_EVERY - 1 frames beyond them in the
    same direction started from that solution too; each keeps the lower cost, a block up to
    its first frame that does not improve (a frame with too few landmarks follows its
    previous frame). The ends of blocks that improved throughout carry on, so a better basin
    spreads along a run of frames, SEED_EVERY frames a pass."""
    n = len(Rj)
    Rj, its, conv, cost = Rj.copy(), its.copy(), conv.copy(), cost.copy()
    over = rms > threshold_m
    cand = ~conv | ~enough
    cand[1:] |= over[1:] & ~over[:-1]
    cand[:-1] |= over[:-1] & ~over[1:]
    j = np.flatnonzero(_jump_frames(_jumps(ch, Rj)))
    cand[j] = cand[j - 1] = True
    # fronts[d]: frames to solve from frame (i + d)'s posture; the block runs on in direction -d
    fronts = {-1: np.flatnonzero(cand), 1: np.flatnonzero(cand)}
    for _ in range(MAX_PASSES):
        if all(f.size == 0 for f in fronts.values()):
            break
        followed = np.zeros(n, dtype=bool)
        nxt = {-1: [], 1: []}
        for d in (-1, 1):
            f = fronts[d]
            f = f[(f + d >= 0) & (f + d < n) & ~followed[f]]
            if f.size == 0:
                continue
            blocks = [np.arange(i, i - d * SEED_EVERY, -d) for i in f]
            blocks = [b[(b >= 0) & (b < n)] for b in blocks]
            rows = np.concatenate(blocks)
            start = Rj[np.concatenate([np.full(len(b), i + d) for i, b in zip(f, blocks)])]
            few = ~enough[rows]
            centre = np.where(few[:, None, None, None], start, Rj0[rows])
            s_ = _solve(ch, meas[rows], W[rows], start, centre, **kw)
            its[rows] += s_.iterations
            lower = s_.cost < cost[rows] * (1.0 - 1e-9) - 1e-18
            better = s_.converged & (~conv[rows] | lower | (few & (d == -1)))
            pos = 0
            for i, b in zip(f, blocks):
                ok = better[pos:pos + len(b)]
                kept = len(b) if ok.all() else int(np.argmin(ok))
                if kept:
                    sel = slice(pos, pos + kept)
                    k = b[:kept]
                    Rj[k], conv[k], cost[k] = s_.Rj[sel], s_.converged[sel], s_.cost[sel]
                    followed[k[~enough[k]]] = True
                    if kept == len(b) and 0 <= b[-1] - d < n:
                        nxt[d].append(b[-1] - d)  # the front carries on
                pos += len(b)
        fronts = {d: np.unique(np.array(v, dtype=int)) for d, v in nxt.items()}
    return Rj, its, conv, cost


# --------------------------------------------------------------------------- files
@dataclass(frozen=True)
class IKInput:
    """Landmarks of a file in the model's thorax frame, ready for :func:`inverse_kinematics`.

    Attributes
    ----------
    positions : dict ISB name -> ndarray (N, 3)
        Metres, model thorax frame.
    time, rows : ndarray (N,)
        Time (s) and 1-based file lines (frame numbers of a .c3d).
    source : str
    units : str
        The unit the file declares.
    mapping : dict
        File marker name -> ISB name.
    thorax_rotation : ndarray (N, 3, 3)
        The measured ISB thorax frame in the laboratory (columns X, Y, Z).
    """

    positions: dict
    time: np.ndarray
    rows: np.ndarray
    source: str
    units: str
    mapping: dict
    thorax_rotation: np.ndarray

    def at_times(self, time: np.ndarray) -> "IKInput":
        """The frames at ``time`` (s; e.g. a motion made from a part, or every k-th frame,
        of this file), matched to within 1e-6 of the step; an error names a time the file
        does not have."""
        t = np.asarray(time, float)
        if t.shape == self.time.shape and np.array_equal(t, self.time):
            return self
        tol = 1e-6 * (float(np.median(np.diff(self.time))) if self.time.size > 1 else 1.0)
        k = np.clip(np.searchsorted(self.time, t - tol), 0, max(self.time.size - 1, 0))
        bad = np.flatnonzero(~(np.abs(self.time[k] - t) <= tol)) if self.time.size else np.arange(t.size)
        if bad.size:
            raise MotionDataError(f"{self.source}: the motion's frame at t = {t[bad[0]]:g} s is not a frame of this "
                                  "landmark file; IK fits the file's own frames (give the file, or a part of it)")
        return IKInput({n: v[k] for n, v in self.positions.items()}, self.time[k], self.rows[k], self.source,
                       self.units, self.mapping, self.thorax_rotation[k])


def read_landmarks(model, path: str | os.PathLike, *, landmarks: Mapping[str, str] | None = None,
                   ignore=()) -> IKInput:
    """Read a .trc (or .c3d) file and express its landmarks in the model's thorax frame.

    The file is read by :func:`musclefit.motion.trc.read_trc` (names mapped as there: the
    Seth 2019 names, ISB names, or ``landmarks={file name: ISB name}``; ``ignore`` leaves
    markers out). The thorax frame is the ISB one of the file's IJ, C7 (or IJC7) and PX, T8
    (or PXT8), as :mod:`musclefit.motion.trc` builds it; every landmark p becomes

    .. math::

        p_{model} = IJ_{model} + E_T\\, R_t^T (p - IJ),

    with :math:`R_t` the measured thorax frame and :math:`E_T` the ISB thorax axes in the
    model's thorax frame (:func:`musclefit.kinematics.isb_axes`): the model's thorax is where
    the measured one is.

    Raises
    ------
    MotionDataError
        The reader's errors; thorax landmarks missing; the file's unit contradicted by the
        distances between its landmarks (e.g. metres in a file that says mm).
    """
    from .motion.frames import LandmarkGeometryError, thorax_frame_from_midpoints
    from .motion.trc import _mapping_for, read_c3d, read_trc
    from .kinematics import isb_axes

    p = Path(path)
    if not p.is_file():
        raise MotionDataError(f"{p}: is a folder; give a .trc or .c3d file" if p.is_dir() else f"{p}: no such file")
    is_c3d = p.suffix.lower() == ".c3d"
    data = read_c3d(p) if is_c3d else read_trc(p, gaps=True)  # gaps become zero weights, not errors
    src = str(p)
    ignore = set(ignore)
    names = [k for k in data.positions if k not in ignore]
    mapping = _mapping_for(names, landmarks, src)
    extra = [k for k in names if k not in mapping]
    if extra:
        raise MotionDataError(f"{src}: marker(s) {', '.join(map(repr, extra))} are not in the landmark mapping; map "
                              "them (landmarks={file name: ISB name}) or leave them out (ignore=(...))")
    missing = [k for k in mapping if k not in data.positions]
    if missing:
        raise MotionDataError(f"{src}: landmark(s) {', '.join(map(repr, missing))} of the mapping are not in the file")
    isb = {}
    for k, v in mapping.items():
        if v in isb:
            raise MotionDataError(f"{src}: two markers are mapped to the ISB landmark {v!r}")
        isb[v] = np.asarray(data.positions[k], float)
    where = "POINT:UNITS: " if is_c3d else "line 3: "
    _check_spread(_median_spread(isb), src, data.units, _UNIT_SCALE.get(data.units, 1.0), where)
    if "IJ" not in isb or not ({"C7", "IJC7"} & set(isb)) or not ("PXT8" in isb or {"PX", "T8"} <= set(isb)):
        raise MotionDataError(
            f"{src}: the thorax frame needs IJ, C7 (or IJC7) and PX with T8 (or PXT8); found "
            f"{', '.join(sorted(isb))}; add them or map the file's names onto them (landmarks=...)")
    ij = isb["IJ"]
    m1 = isb["IJC7"] if "IJC7" in isb else 0.5 * (ij + isb["C7"])
    m2 = isb["PXT8"] if "PXT8" in isb else 0.5 * (isb["PX"] + isb["T8"])
    try:
        th = thorax_frame_from_midpoints(ij, m1, m2)
    except LandmarkGeometryError as exc:
        shown = ", ".join(str(int(data.lines[i])) for i in exc.frames[:10])
        raise MotionDataError(f"{src}: line(s) {shown}: {exc}") from None
    ET = isb_axes(model)["thorax"]
    ij_model = np.asarray(model.spec.landmarks["IJ"][1], float) if "IJ" in model.spec.landmarks else np.zeros(3)
    Mx = np.einsum("ij,nkj->nik", ET, th.rotation)  # E_T R_t^T
    out = {k: ij_model + np.einsum("nij,nj->ni", Mx, v - ij) for k, v in isb.items()}
    return IKInput(out, np.asarray(data.time, float), np.asarray(data.lines), src, data.units, dict(mapping),
                   th.rotation)


def inverse_kinematics_file(model, path: str | os.PathLike, weights: Mapping | None = None, *,
                            landmarks: Mapping[str, str] | None = None, ignore=(), **kwargs) -> IKResult:
    """:func:`read_landmarks` then :func:`inverse_kinematics` (its keywords pass through).

    ``weights`` are by ISB name (``{"AA": 2.0}``) or by the file's marker name
    (``{"aa": 2.0}``).
    """
    inp = read_landmarks(model, path, landmarks=landmarks, ignore=ignore)
    if weights is not None:
        weights = {inp.mapping.get(k, k): v for k, v in weights.items()}
        weights = {k: v for k, v in weights.items() if k not in THORAX_LANDMARKS}
    return inverse_kinematics(model, inp.positions, weights, time=inp.time, rows=inp.rows, source=inp.source,
                              **kwargs)


# --------------------------------------------------------------------------- marker placement
#: The opening frames of a trial are a static posture while every fitted landmark stays within
#: this distance (m) of its mean position over the first STATIC_MIN_S seconds.
STATIC_TOL_M = 0.005
#: A static posture must last at least this long (s) to place markers on it ...
STATIC_MIN_S = 0.1
#: ... and at most this much of it is used (s).
STATIC_MAX_S = 1.0
#: Marker placement choices of :func:`choose_placement` besides a static trial's path.
PLACEMENTS = ("auto", "opening", "model")


class MarkerPlacementWarning(UserWarning):
    """Markers could not be placed on the subject's static posture: the model's own are fitted."""


@dataclass(frozen=True)
class MarkerPlacement:
    """The model's markers placed where a static trial's markers are, at its static posture.

    This is OpenSim's MarkerPlacer (the ScaleTool's second step): the static trial's marker
    positions are averaged over its frames, inverse kinematics with the model's current
    markers gives the static posture, and every marker the trial has is moved, in its bone's
    frame, to where the trial's marker is at that posture (its error there becomes 0). The
    markers are the model's *virtual* markers, kept apart from its bony landmarks: those still
    define the ISB frames, the contact points and everything else of the model. Skin markers,
    or a tracker's virtual landmarks, sit centimetres from the bony landmarks they stand for
    (over DAS4's AA, TS and AI, 20-60 mm on the Seth 2019 trials); fitting the bony landmarks
    to them bends the posture to absorb that offset.

    Attributes
    ----------
    markers : dict name -> (bone, ndarray (3,))
        The placed markers (metres, bone frame): ``landmark_positions`` of
        :func:`inverse_kinematics`; ``[markers.<name>]`` when written into a model file.
    coordinates : ndarray (9,)
        The static posture (rad, ``model.coordinate_names``).
    moved_m : dict name -> float
        How far each marker moved from the model's (m).
    rms_before_m : float
        Marker RMS at the static posture with the model's markers (m); after placement it is 0.
    source : str
        The static trial, and which of its frames (e.g. ``ABD01.trc, opening frames (lines
        6-106, 0.00-1.00 s)`` or ``static.trc (static trial, 50 frames)``).
    posture : str
        ``"inverse kinematics"`` (of the averaged static frames) or ``"given"``.
    """

    markers: dict
    coordinates: np.ndarray
    moved_m: dict
    rms_before_m: float
    source: str
    posture: str = "inverse kinematics"

    def summary(self) -> str:
        moved = ", ".join(f"{k} {v * 1e3:.1f}" for k, v in self.moved_m.items())
        return (f"markers placed on {self.source} (static posture by {self.posture}; marker RMS there "
                f"{self.rms_before_m * 1e3:.1f} mm before placement): moved by {moved} mm")

    def metadata(self) -> dict:
        """JSON-ready: what a results file records of the placement."""
        return dict(source=self.source, posture=self.posture, rms_before_mm=round(self.rms_before_m * 1e3, 3),
                    moved_mm={k: round(v * 1e3, 3) for k, v in self.moved_m.items()},
                    markers={k: dict(bone=b, position_m=[round(float(x), 7) for x in p])
                             for k, (b, p) in self.markers.items()},
                    static_coordinates_rad=[round(float(x), 7) for x in self.coordinates])


def place_markers(model, landmarks: Mapping[str, np.ndarray], weights: Mapping | None = None, *,
                  coordinates: np.ndarray | None = None, source: str = "<static landmarks>") -> MarkerPlacement:
    """Place the model's markers on a static trial (OpenSim's MarkerPlacer; see :class:`MarkerPlacement`).

    Parameters
    ----------
    model : ShoulderModel
    landmarks : mapping ISB name -> ndarray (N, 3)
        The static trial's landmarks in the model's thorax frame (metres;
        :func:`read_landmarks`), averaged over the N frames (NaN cells left out).
    weights : mapping, optional
        Marker weights of the static inverse kinematics (as :func:`inverse_kinematics`).
    coordinates : ndarray (9,), optional
        The static posture, when it is known (e.g. a posture the subject was placed in);
        otherwise inverse kinematics with the model's current markers finds it.
    source : str
        Name of the static trial for messages and the record.

    Raises
    ------
    MotionDataError
        As :func:`inverse_kinematics` for the averaged frame; or a static posture IK could
        not fit (not converged, too few markers).
    """
    pos, _ = _check_landmarks(landmarks, source)
    mean = {k: np.nanmean(v, axis=0) for k, v in pos.items()}
    ch = _chain(model)
    names = list(FITTED_LANDMARKS)
    if coordinates is None:
        r = inverse_kinematics(model, {k: v[None] for k, v in mean.items()}, weights, threshold_m=1.0,
                               retry=False, source=source)
        if r.status[0] != "ok":
            raise MotionDataError(f"{source}: the static posture cannot be fitted ({r.status[0]}: {r.note[0]}); "
                                  "markers are not placed. Check the static trial, or give its posture")
        q = r.coordinates[0]
        posture = "inverse kinematics"
    else:
        q = np.asarray(coordinates, float)
        if q.shape != (9,) or not np.all(np.isfinite(q)):
            raise ProblemError(f"{source}: the static posture must be 9 finite coordinates "
                               f"({', '.join(model.coordinate_names)}); got shape {q.shape}")
        posture = "given"
    ev = ch.evaluate(ch.joint_rotations(q[None]), jac=False)
    meas = np.array([mean.get(n, np.zeros(3)) for n in names])[None]
    rms_before = float(_rms(ev["X"], meas, np.array([[float(n in mean) for n in names]]))[0])
    placed, moved = {}, {}
    for k, name in enumerate(names):
        if name not in mean:
            continue
        b = int(ch.point_bone[k])
        p = ev["R"][0, b].T @ (mean[name] - ev["O"][0, b])
        placed[name] = (ch.BONES[b], p)
        moved[name] = float(np.linalg.norm(p - ch.points[k]))
    return MarkerPlacement(placed, q, moved, rms_before, source, posture)


def static_window(time: np.ndarray, landmarks: Mapping[str, np.ndarray], *, tol_m: float = STATIC_TOL_M,
                  min_s: float = STATIC_MIN_S, max_s: float = STATIC_MAX_S) -> int | None:
    """How many opening frames of a trial hold a static posture (None: fewer than ``min_s``).

    The opening frames are static while every fitted landmark stays within ``tol_m`` of its
    mean over the first ``min_s`` seconds; at most ``max_s`` seconds are taken.
    """
    t = np.asarray(time, float)
    if t.size < 2:
        return None
    P = np.stack([np.asarray(v, float) for k, v in landmarks.items() if k in FITTED_LANDMARKS], axis=1)
    k0 = int(np.searchsorted(t, t[0] + min_s - 1e-9)) + 1
    if k0 > t.size or k0 < 2:
        return None
    m0 = np.nanmean(P[:k0], axis=0)
    d = np.linalg.norm(P - m0, axis=-1)
    far = np.nanmax(np.where(np.isfinite(d), d, 0.0), axis=1) > tol_m
    gone = np.isnan(P[..., 0]).any(axis=1)  # a marker missing: not a static frame to place on
    stop = int(np.argmax(far | gone)) if (far | gone).any() else t.size
    if stop < k0:
        return None
    return min(stop, int(np.searchsorted(t, t[0] + max_s + 1e-9)))


def choose_placement(model, inp: "IKInput", placement: str | os.PathLike = "auto") -> MarkerPlacement | None:
    """The markers IK fits to a trial (None: the model's own; see :class:`MarkerPlacement`).

    ``placement``:

    - ``"auto"`` (the default): the model's placed markers when its file has them
      (``[markers]``, written by ``musclefit scale --static``); else markers placed on the
      trial's opening static frames (:func:`static_window`) when it opens with one; else the
      model's landmarks, with a :class:`MarkerPlacementWarning`.
    - ``"opening"``: placed on the trial's opening static frames (an error if it has none).
    - ``"model"``: the model's own markers (its ``[markers]``, else its bony landmarks).
    - a path: placed on that static trial (every frame of it; .trc or .c3d).
    """
    if not isinstance(placement, (str, os.PathLike)):
        raise ProblemError(f"marker placement {placement!r}: give 'auto', 'opening', 'model' or a static trial file")
    if isinstance(placement, str) and placement in PLACEMENTS:
        if placement == "model" or (placement == "auto" and getattr(model.spec, "markers", None)):
            return None
        stop = static_window(inp.time, inp.positions)
        if stop is None:
            msg = (f"{inp.source}: does not open with a static posture (every marker within "
                   f"{STATIC_TOL_M * 1e3:g} mm for {STATIC_MIN_S:g} s)")
            if placement == "opening":
                raise MotionDataError(msg + "; give a static trial to place the markers on (--markers FILE)")
            warnings.warn(msg + ", so no markers are placed on it: the model's own landmarks are fitted, which "
                          "sit centimetres from skin markers. Give a static trial (--markers FILE), or a model "
                          "scaled with one (musclefit scale --static)", MarkerPlacementWarning, stacklevel=2)
            return None
        name = Path(inp.source).name
        unit = "frames" if name.lower().endswith(".c3d") else "lines"  # a .c3d's rows are its frame numbers
        src = (f"{name}, opening frames ({unit} {int(inp.rows[0])}-{int(inp.rows[stop - 1])}, "
               f"{inp.time[0]:.2f}-{inp.time[stop - 1]:.2f} s)")
        return place_markers(model, {k: v[:stop] for k, v in inp.positions.items()}, source=src)
    p = Path(placement)
    if not p.exists():
        raise MotionDataError(f"{p}: no such file; the markers to fit are auto, opening, model or a static trial "
                              "file (.trc or .c3d) to place them on")
    static = read_landmarks(model, p)
    return place_markers(model, static.positions, source=f"{p.name} (static trial, {len(static.time)} frames)")
