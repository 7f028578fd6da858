r"""Symbolic (CasADi) forward kinematics of an OpenSim model read by :func:`musclefit.osim.read_osim`.

:class:`OsimKinematics` turns an :class:`~musclefit.osim.OsimModel` into CasADi expressions
of a coordinate vector ``q`` (SX or MX): the pose of every body in ground, the path points
of every muscle, the pose of every wrap object, and (with :mod:`musclefit.wrapping`) the
wrapped muscle-tendon length, whose jacobian gives the moment arms. Everything is derived
from the parsed file; nothing is specific to one model.

Conventions (all checked against OpenSim 4.6 in ``tests/test_osim_kinematics.py``)
----------------------------------------------------------------------------------
A pose ``(R, p)`` maps body coordinates to ground: ``x_ground = R x_body + p``; ``R`` is
3x3 (its columns are the body axes in ground), ``p`` the body origin in ground (3x1).
Coordinates are in their internal units (rad, m).

Frames. A ``PhysicalOffsetFrame`` is ``(rot_xyz(orientation), translation)`` in its body
(``orientation`` body-fixed X-Y-Z, ``SimTK::Rotation::setRotationToBodyFixedXYZ``). For a
joint with parent offset frame ``P`` (on body ``a``) and child offset frame ``C`` (on body
``b``), ``X_G_b = X_G_a X_a_P X_PC(q) X_b_C^{-1}``.

``CustomJoint`` (and ``PinJoint``, ``BallJoint``, ``WeldJoint`` as :mod:`musclefit.osim`
expresses them), Simbody's ``MobilizedBody::FunctionBased``
(``FunctionBasedImpl::calcMobilizerTransformFromQ``):
``R_PC = R(a_1, f_1) R(a_2, f_2) R(a_3, f_3)``, ``p_PC = sum_k f_{3+k} a_{3+k}/|a_{3+k}|``,
each ``f`` the TransformAxis function of its coordinate (``R(a, f)`` the rotation by ``f``
about the unit axis ``a``, axes fixed in the moving frame as the product says).

``ScapulothoracicJoint`` (OpenSim ``Simulation/SimbodyEngine/ScapulothoracicJoint.cpp``,
``extendAddToSystem``, and Simbody ``RigidBodyNodeSpec_Ellipsoid.h``, ``calcX_FM``): a chain
of three Simbody mobilisers through two massless bodies,

1. ``MobilizedBody::Ellipsoid`` with radii ``(r_y, r_x, r_z)`` (``thoracic_ellipsoid_radii_x_y_z``
   swizzled), inboard frame ``F = P * Rz(pi/2)`` (the parent offset frame turned by +90 deg
   about its z: OpenSim builds it as body-fixed XYZ ``(o_1, o_2, o_3 + pi/2)`` from the
   parent frame's orientation ``o``, at the parent frame's origin: the ellipsoid centre is
   the parent offset frame's origin), outboard frame ``M = Rz(pi/2)`` in the first massless
   body. With Euler angles (OpenSim sets ``setUseEulerAngles``), coordinates 1-3
   (abduction, elevation, upward rotation; by position in the joint, not by name):
   ``R_FM = rot_xyz(q_1, q_2, q_3)`` and ``p_FM = (s_x n_x, s_y n_y, s_z n_z)`` with
   ``n = R_FM e_z`` and ``s = (r_y, r_x, r_z)``. So the M origin lies on the ellipsoid
   surface, but ``M_z`` is in general *not* the surface normal there (Simbody's comment
   says it is; the code puts the point at ``s * n``, which is the normal point only on a
   sphere).
2. ``MobilizedBody::Pin`` with ``X_PF = X_BM = W``, ``W`` a frame at
   ``(o_x, o_y, 0)`` (``scapula_winging_axis_origin``) whose z is
   ``d = (-sin w, cos w, 0)`` (``scapula_winging_axis_direction`` ``w``), both in the first
   massless body: a rotation by coordinate 4 (winging) about the line through ``o`` along
   ``d``: ``R = R(d, q_4)``, ``p = o - R o``.
3. ``MobilizedBody::Weld`` of the second massless body to the child body at the child
   offset frame: the child offset frame *is* the second massless body's frame.

Hence ``X_PC = (Rz(pi/2), 0) (R_FM, p_FM) (Rz(-pi/2), 0) (R(d, q_4), o - R(d, q_4) o)``.
In the parent offset frame the joint origin (with ``o = 0``) is
``(-r_x n_y, r_y n_x, r_z n_z)``: on the ellipsoid of radii ``(r_x, r_y, r_z)`` about the
parent offset frame's axes, for any coordinates.

Functions (TransformAxis, MovingPathPoint): ``Constant``, ``LinearFunction``
(``slope*x + intercept``), ``PolynomialFunction`` (highest power first),
``PiecewiseLinearFunction`` and ``SimmSpline`` as OpenSim evaluates them (OpenSim
``Common/SimmSpline.cpp``, ``PiecewiseLinearFunction.cpp``: the SIMM spline's end conditions
from third divided differences, linear extrapolation with the end slopes outside the
knots), each scaled by any ``MultiplierFunction``. OpenSim 4 reads ``NaturalCubicSpline``
as ``SimmSpline`` (``RegisterTypes_osimCommon.cpp``: ``renameType``), so every ``spline``
of the reader is evaluated as a SimmSpline here. (Note: ``OsimFunction.__call__`` in
:mod:`musclefit.osim` evaluates splines as natural cubic splines and piecewise-linear
functions with clamping, which differ from OpenSim; this module does not use it.)

Path points: fixed; ``MovingPathPoint`` location ``(f_x(c_x), f_y(c_y), f_z(c_z))``
with each coordinate value *clamped to its range* first (OpenSim
``MovingPathPoint::getLocation``); ``ConditionalPathPoint`` active when its coordinate is
in ``[lo - 1e-5, hi + 1e-5]`` (``ConditionalPathPoint::isActive``), returned as a 0/1
expression.

Moment arms: ``-jacobian(L, q)`` is ``-dL/dq`` of these coordinates, which equals OpenSim's
central differences of its own lengths. OpenSim's ``Muscle.computeMomentArm`` is not that in
general: it projects onto the kinematic constraints, it is taken with respect to Simbody's
generalised *speeds* (for the ScapulothoracicJoint's Ellipsoid mobiliser: the angular velocity in
F, ``w = E(q) qdot`` with ``E = [e_x, R_x(q_1) e_y, R_x(q_1) R_y(q_2) e_z]``), and it leaves
out a MovingPathPoint's motion along a segment to a point of the same body; see
``tests/test_osim_kinematics.py``, which reproduces it exactly with those three terms.

Not done here: kinematic constraints (``PointConstraint``, ``CoordinateCouplerConstraint``)
are not enforced, every coordinate is independent (as OpenSim with
``setValue(..., enforceConstraints=False)``); :meth:`OsimKinematics.point_constraint_errors`
gives the violation of each PointConstraint. Locked and clamped flags are ignored (a given
value is used as it is). Joints other than the ones :mod:`musclefit.osim` reads, and the
``WrapTorus``, are refused with a :class:`~musclefit.errors.ModelFileError`.
"""
from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ModelFileError
from ..osim import Joint, Muscle, OsimFunction, OsimModel, PathPoint, WrapObject
from ..spatial import ca_axis_angle, ca_rot_xyz, rot_xyz

__all__ = ["GroundPathPoint", "OsimKinematics", "osim_function_expr", "simm_spline_coefficients"]

# OpenSim Common/SimmMacros.h
_TINY_NUMBER = 1e-7
# ConditionalPathPoint::isActive tolerance
_CONDITIONAL_TOL = 1e-5
# at most this many ConditionalPathPoints with a symbolic activity in one muscle (2^k paths)
_MAX_CONDITIONAL = 4

_RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------- functions
def simm_spline_coefficients(x: Sequence[float], y: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients ``b, c, d`` of OpenSim's ``SimmSpline::calcCoefficients`` (a transcription).

    On knot interval k, ``f(t) = y_k + dx (b_k + dx (c_k + dx d_k))`` with ``dx = t - x_k``.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(x)
    b = np.zeros(n)
    c = np.zeros(n)
    d = np.zeros(n)
    if n < 2:
        raise ValueError("a SimmSpline needs at least 2 points")
    if n == 2:
        t = max(_TINY_NUMBER, x[1] - x[0])
        b[:] = (y[1] - y[0]) / t
        return b, c, d
    nm1, nm2 = n - 1, n - 2
    d[0] = max(_TINY_NUMBER, x[1] - x[0])
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, nm1):
        d[i] = max(_TINY_NUMBER, x[i + 1] - x[i])
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    b[0] = -d[0]
    b[nm1] = -d[nm2]
    c[0] = 0.0
    c[nm1] = 0.0
    if n > 3:
        d31 = max(_TINY_NUMBER, x[3] - x[1])
        d20 = max(_TINY_NUMBER, x[2] - x[0])
        d1 = max(_TINY_NUMBER, x[nm1] - x[n - 3])
        d2 = max(_TINY_NUMBER, x[nm2] - x[n - 4])
        d30 = max(_TINY_NUMBER, x[3] - x[0])
        d3 = max(_TINY_NUMBER, x[nm1] - x[n - 4])
        c[0] = c[2] / d31 - c[1] / d20
        c[nm1] = c[nm2] / d1 - c[n - 3] / d2
        c[0] = c[0] * d[0] * d[0] / d30
        c[nm1] = -c[nm1] * d[nm2] * d[nm2] / d3
    for i in range(1, n):
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[nm1] /= b[nm1]
    for j in range(nm1):
        i = nm2 - j
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    b[nm1] = (y[nm1] - y[nm2]) / d[nm2] + d[nm2] * (c[nm2] + 2.0 * c[nm1])
    for i in range(nm1):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] *= 3.0
    c[nm1] *= 3.0
    d[nm1] = d[nm2]
    return b, c, d


def _piecewise_expr(x, xs, ys, b, c=None, d=None):
    """OpenSim's evaluation of a knot-based function: polynomial pieces, linear outside."""
    xs = [float(v) for v in xs]
    ys = [float(v) for v in ys]
    n = len(xs)

    def piece(k):
        dx = x - xs[k]
        if c is None:
            return ys[k] + dx * float(b[k])
        return ys[k] + dx * (float(b[k]) + dx * (float(c[k]) + dx * float(d[k])))

    v = ys[n - 1] + (x - xs[n - 1]) * float(b[n - 1])  # x > x_{n-1}
    for k in range(n - 2, -1, -1):
        v = ca.if_else(x <= xs[k + 1], piece(k), v)
    return ca.if_else(x < xs[0], ys[0] + (x - xs[0]) * float(b[0]), v)


def osim_function_expr(f: OsimFunction, x, where: str = "function"):
    """CasADi expression of an OpenSim function ``f`` (as :mod:`musclefit.osim` parsed it) at ``x``.

    Raises :class:`ModelFileError` (naming ``where``) for a kind this module does not evaluate.
    """
    if f.kind == "constant":
        v = float(f.params[0])
    elif f.kind == "linear":
        v = float(f.params[0]) * x + float(f.params[1])
    elif f.kind == "polynomial":
        v = 0.0
        for coef in f.params:  # highest power first (SimTK::Function::Polynomial)
            v = v * x + float(coef)
    elif f.kind == "piecewise":
        xs, ys = f.params
        if len(xs) < 2:
            raise ModelFileError(f"{where}: PiecewiseLinearFunction needs at least 2 points")
        b = [(ys[i + 1] - ys[i]) / max(_TINY_NUMBER, xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
        b.append(b[-1])
        v = _piecewise_expr(x, xs, ys, b)
    elif f.kind == "spline":
        xs, ys = f.params
        b, c, d = simm_spline_coefficients(xs, ys)
        v = _piecewise_expr(x, xs, ys, b, c, d)
    else:
        raise ModelFileError(f"{where}: function kind {f.kind!r} is not supported by the symbolic "
                             "kinematics (supported: constant, linear, polynomial, piecewise, spline)")
    return float(f.scale) * v


# --------------------------------------------------------------------------- helpers
def _dm(a) -> ca.DM:
    return ca.DM(np.asarray(a, dtype=float))


def _compose(X1, X2):
    R1, p1 = X1
    R2, p2 = X2
    return ca.mtimes(R1, R2), p1 + ca.mtimes(R1, p2)


def _offset(frame) -> tuple[ca.DM, ca.DM]:
    return _dm(rot_xyz(frame.orientation)), _dm(np.reshape(frame.translation, (3, 1)))


def _offset_inv(frame) -> tuple[ca.DM, ca.DM]:
    R = rot_xyz(frame.orientation)
    p = np.asarray(frame.translation, dtype=float)
    return _dm(R.T), _dm((-R.T @ p).reshape(3, 1))


@dataclass(frozen=True)
class GroundPathPoint:
    """One path point of a muscle in ground.

    ``position`` is a 3x1 expression; ``active`` is 1.0 (fixed and moving points, or a
    ConditionalPathPoint whose coordinate is held at its default inside the range), 0.0, or
    a 0/1 CasADi expression (a ConditionalPathPoint whose coordinate is an input).
    ``index`` is the point's 0-based index in the muscle's PathPointSet.
    """

    name: str
    kind: str
    body: str
    position: Any
    active: Any
    index: int


# --------------------------------------------------------------------------- main class
class OsimKinematics:
    """Forward kinematics of an OpenSim model as CasADi expressions.

    Parameters
    ----------
    model : OsimModel
        From :func:`musclefit.osim.read_osim`.
    coordinates : sequence of str, optional
        The coordinates that make up the input vector ``q``, in this order. Default: every
        coordinate of the model, in model (joint) order. The others are held at their
        ``default_value``.

    Example::

        kin = OsimKinematics(read_osim(SETH_OSIM))
        q = ca.SX.sym("q", len(kin.coordinate_names))
        P = kin.poses(q)                       # {body: (R, p)}
        R, p = P["humerus"]
        L = kin.muscle_length("TeresMinor", q, P)
        r = -ca.jacobian(L, q)                 # moment arms -dL/dq
        kin.evaluate_poses(kin.default_q())["humerus"][1]     # numpy, (3,)
    """

    def __init__(self, model: OsimModel, coordinates: Sequence[str] | None = None):
        self.model = model
        coords = model.coordinates()
        if coordinates is None:
            coordinates = list(coords)
        coordinates = tuple(str(c) for c in coordinates)
        unknown = [c for c in coordinates if c not in coords]
        if unknown:
            raise ModelFileError(f"{model.path}: unknown coordinate(s) {', '.join(map(repr, unknown))}; "
                                 f"the model has {', '.join(coords)}")
        if len(set(coordinates)) != len(coordinates):
            raise ModelFileError(f"{model.path}: a coordinate is given twice in {coordinates}")
        self.coordinate_names: tuple[str, ...] = coordinates
        self._coords = coords
        self._joint_of = {j.child.body: j for j in model.joints}
        for j in model.joints:
            self._check_joint(j)
        self._order = self._body_order()
        self._functions: dict = {}

    # -- bookkeeping ----------------------------------------------------------------
    @property
    def body_names(self) -> tuple[str, ...]:
        """Every body of the model (ground first), parents before children."""
        return ("ground",) + self._order

    @property
    def n_q(self) -> int:
        return len(self.coordinate_names)

    def default_q(self) -> np.ndarray:
        """The model defaults of the input coordinates."""
        return np.array([self._coords[c].default for c in self.coordinate_names])

    def ranges(self) -> np.ndarray:
        """``(n_q, 2)`` coordinate ranges (min, max) of the input coordinates."""
        return np.array([self._coords[c].range for c in self.coordinate_names], dtype=float)

    def motion_type(self, coordinate: str) -> str:
        """``"translational"`` if the coordinate drives a translation axis of a CustomJoint,
        else ``"rotational"`` (as OpenSim decides it from the joint; the reader's
        ``motion_type`` field keeps what the file says, which may be absent)."""
        for j in self.model.joints:
            for ax in j.axes:
                if coordinate in ax.coordinates:
                    return "rotational" if ax.is_rotation else "translational"
        if coordinate not in self._coords:
            raise KeyError(coordinate)
        return "rotational"

    def _body_order(self) -> tuple[str, ...]:
        order: list[str] = []
        seen: set[str] = set()

        def visit(body, stack=()):
            if body == "ground" or body in seen:
                return
            if body in stack:
                raise ModelFileError(f"{self.model.path}: the joints form a loop through body {body!r}")
            if body not in self._joint_of:
                raise ModelFileError(f"{self.model.path}: no joint has body {body!r} as its child")
            visit(self._joint_of[body].parent.body, stack + (body,))
            seen.add(body)
            order.append(body)

        for b in self.model.bodies:
            visit(b)
        return tuple(order)

    def _check_joint(self, j: Joint) -> None:
        where = f"{self.model.path}: joint {j.name!r} ({j.type})"
        if j.type == "ScapulothoracicJoint":
            if len(j.coordinates) != 4:
                raise ModelFileError(f"{where}: a ScapulothoracicJoint has 4 coordinates, got {len(j.coordinates)}")
            for key, n in (("ellipsoid_radii", 3), ("winging_axis_origin", 2), ("winging_axis_direction", 1)):
                v = j.extra.get(key)
                if v is None or len(v) != n:
                    raise ModelFileError(f"{where}: missing {key} ({n} numbers) in the parsed joint")
            if not all(r > 0 for r in j.extra["ellipsoid_radii"]):
                raise ModelFileError(f"{where}: thoracic_ellipsoid_radii_x_y_z must be positive, "
                                     f"got {j.extra['ellipsoid_radii']}")
            return
        if j.type == "WeldJoint":
            return
        if j.type not in ("CustomJoint", "PinJoint", "BallJoint"):
            raise ModelFileError(f"{where}: joint type {j.type!r} is not supported by the symbolic kinematics")
        for ax in j.axes:
            if not (ax.name.startswith("rotation") or ax.name.startswith("translation")):
                raise ModelFileError(f"{where}: TransformAxis {ax.name!r} is neither rotationN nor translationN")
            if len(ax.coordinates) > 1:
                raise ModelFileError(f"{where} {ax.name}: a TransformAxis of several coordinates is not supported")
            if not ax.coordinates and ax.function.kind != "constant":
                raise ModelFileError(f"{where} {ax.name}: a {ax.function.kind} function without a coordinate "
                                     "is not defined in OpenSim; give its coordinate or make it a Constant")
            osim_function_expr(ax.function, 0.0, f"{where} {ax.name}")  # refuses unknown kinds now

    # -- coordinates ----------------------------------------------------------------
    def _check_q(self, q):
        if isinstance(q, (ca.SX, ca.MX, ca.DM)):
            if q.numel() != self.n_q or min(q.shape) > 1:
                raise ValueError(f"q must be a vector of {self.n_q} coordinates "
                                 f"({', '.join(self.coordinate_names)}), got shape {q.shape}")
            return q if q.shape[1] == 1 else q.T
        arr = np.asarray(q, dtype=float).reshape(-1)
        if arr.size != self.n_q:
            raise ValueError(f"q must have {self.n_q} entries ({', '.join(self.coordinate_names)}), got {arr.size}")
        return ca.DM(arr)

    def values(self, q) -> dict:
        """``{coordinate: value}`` for every coordinate: ``q[i]`` for the inputs, the default otherwise
        (floats when ``q`` is numeric, so that numbers in give numbers out)."""
        q = self._check_q(q)
        vals: dict = {name: float(c.default) for name, c in self._coords.items()}
        numeric = isinstance(q, ca.DM)
        for i, name in enumerate(self.coordinate_names):
            vals[name] = float(q[i]) if numeric else q[i]
        return vals

    # -- joints ---------------------------------------------------------------------
    def joint_transform(self, joint: Joint | str, values: dict):
        """``(R, p)`` of the joint's child offset frame in its parent offset frame."""
        j = joint if isinstance(joint, Joint) else next((x for x in self.model.joints if x.name == joint), None)
        if j is None:
            raise ModelFileError(f"{self.model.path}: no joint {joint!r}")
        where = f"{self.model.path}: joint {j.name!r} ({j.type})"
        if j.type == "WeldJoint":
            return ca.DM.eye(3), ca.DM.zeros(3, 1)
        if j.type == "ScapulothoracicJoint":
            return self._scapulothoracic(j, values)
        rot = sorted((ax for ax in j.axes if ax.is_rotation), key=lambda a: a.name)
        tra = sorted((ax for ax in j.axes if not ax.is_rotation), key=lambda a: a.name)
        R = ca.DM.eye(3)
        p = ca.DM.zeros(3, 1)
        for ax in rot:
            v = self._axis_value(ax, values, f"{where} {ax.name}")
            if isinstance(v, float) and v == 0.0:
                continue
            R = ca.mtimes(R, ca_axis_angle(ax.axis, v))
        for ax in tra:
            v = self._axis_value(ax, values, f"{where} {ax.name}")
            if isinstance(v, float) and v == 0.0:
                continue
            u = np.asarray(ax.axis, dtype=float)
            p = p + v * _dm((u / np.linalg.norm(u)).reshape(3, 1))
        return R, p

    @staticmethod
    def _axis_value(ax, values, where):
        x = values[ax.coordinates[0]] if ax.coordinates else 0.0
        return osim_function_expr(ax.function, x, where)

    def _scapulothoracic(self, j: Joint, values: dict):
        # OpenSim ScapulothoracicJoint::extendAddToSystem; see the module docstring.
        rx, ry, rz = (float(v) for v in j.extra["ellipsoid_radii"])
        semi = ca.DM([ry, rx, rz])
        ox, oy = (float(v) for v in j.extra["winging_axis_origin"])
        w = float(j.extra["winging_axis_direction"][0])
        q1, q2, q3, q4 = (values[c.name] for c in j.coordinates)
        R_FM = ca_rot_xyz([q1, q2, q3])
        p_FM = semi * R_FM[:, 2]
        X = (_dm(_RZ90), ca.DM.zeros(3, 1))                     # parent offset -> F
        X = _compose(X, (R_FM, p_FM))                          # F -> M (ellipsoid mobiliser)
        X = _compose(X, (_dm(_RZ90.T), ca.DM.zeros(3, 1)))     # M -> massless body 1
        d = np.array([-np.sin(w), np.cos(w), 0.0])
        o = ca.DM([ox, oy, 0.0])
        R_w = ca_axis_angle(d, q4)
        return _compose(X, (R_w, o - ca.mtimes(R_w, o)))       # pin about (o, d); weld = child frame

    # -- poses ----------------------------------------------------------------------
    def poses(self, q) -> dict[str, tuple[Any, Any]]:
        """``{body: (R, p)}`` for ground and every body: R (3x3) body -> ground, p (3x1) origin in ground.

        ``q`` is an SX/MX/DM vector (or numbers) of ``len(coordinate_names)`` entries.
        """
        vals = self.values(q)
        out: dict = {"ground": (ca.DM.eye(3), ca.DM.zeros(3, 1))}
        for body in self._order:
            j = self._joint_of[body]
            X = _compose(out[j.parent.body], _offset(j.parent))
            X = _compose(X, self.joint_transform(j, vals))
            out[body] = _compose(X, _offset_inv(j.child))
        return out

    def _poses_or(self, q, poses):
        if poses is None:
            if q is None:
                raise ValueError("give q or poses")
            poses = self.poses(q)
        return poses

    @staticmethod
    def point(body: str, local, poses: dict):
        """A point fixed in ``body`` (``local``, 3 numbers or a 3x1 expression) in ground."""
        R, p = poses[body]
        if not isinstance(local, (ca.SX, ca.MX, ca.DM)):
            local = _dm(np.reshape(np.asarray(local, dtype=float), (3, 1)))
        return p + ca.mtimes(R, local)

    def wrap_pose(self, wrap_object: WrapObject | str, poses: dict):
        """``(R, o)`` of a wrap object's frame in ground: ``x_ground = R x_wrap + o``."""
        w = self._wrap(wrap_object)
        R, p = poses[w.body]
        Rw = ca.mtimes(R, _dm(rot_xyz(w.rotation)))
        return Rw, p + ca.mtimes(R, _dm(np.reshape(w.translation, (3, 1))))

    def _wrap(self, wrap_object) -> WrapObject:
        if isinstance(wrap_object, WrapObject):
            return wrap_object
        try:
            return self.model.wrap_objects[wrap_object]
        except KeyError:
            raise ModelFileError(f"{self.model.path}: no wrap object {wrap_object!r}") from None

    def _muscle(self, muscle) -> Muscle:
        if isinstance(muscle, Muscle):
            return muscle
        try:
            return self.model.muscle(muscle)
        except KeyError:
            raise ModelFileError(f"{self.model.path}: no muscle {muscle!r}") from None

    # -- path points ----------------------------------------------------------------
    def _clamped(self, cname, vals):
        lo, hi = self._coords[cname].range
        v = vals[cname]
        if isinstance(v, float):
            return min(max(v, lo), hi)
        return ca.fmin(ca.fmax(v, lo), hi)

    def path_points(self, muscle: Muscle | str, q=None, poses: dict | None = None) -> list[GroundPathPoint]:
        """Every point of the muscle's PathPointSet in ground (active or not), in order.

        ``q`` is needed for moving and conditional points (their coordinates); ``poses``
        (from :meth:`poses` of the same ``q``) saves recomputing the bodies.
        """
        m = self._muscle(muscle)
        vals = self.values(q) if q is not None else self.values(self.default_q())
        poses = poses if poses is not None else self.poses(q if q is not None else self.default_q())
        out = []
        for k, pp in enumerate(m.points):
            where = f"{self.model.path}: muscle {m.name!r} path point {pp.name!r}"
            active: Any = 1.0
            if pp.kind == "moving":
                local = ca.vertcat(*[osim_function_expr(f, self._clamped(c, vals), f"{where} {axis}_location")
                                     for (c, f), axis in zip(pp.moving, "xyz")])
            else:
                local = _dm(np.reshape(pp.location, (3, 1)))
                if pp.kind == "conditional":
                    active = self._conditional_active(pp, vals)
                elif pp.kind != "fixed":
                    raise ModelFileError(f"{where}: path point kind {pp.kind!r} is not supported")
            out.append(GroundPathPoint(pp.name, pp.kind, pp.body, self.point(pp.body, local, poses), active, k))
        return out

    @staticmethod
    def _conditional_active(pp: PathPoint, vals):
        v = vals[pp.coordinate]
        lo, hi = pp.range[0] - _CONDITIONAL_TOL, pp.range[1] + _CONDITIONAL_TOL
        if isinstance(v, float):
            return 1.0 if lo <= v <= hi else 0.0
        return ca.if_else(ca.logic_and(v >= lo, v <= hi), 1.0, 0.0)

    # -- wraps and lengths ----------------------------------------------------------
    def wrap_specs(self, muscle: Muscle | str, poses: dict, any_wrap_method: bool = False) -> list:
        """:class:`musclefit.wrapping.WrapSpec` of the muscle's active wraps, in PathWrapSet order.

        Inactive wrap objects are left out (OpenSim skips them). A ``WrapTorus`` is refused.
        An ellipsoid wrap with method other than ``hybrid`` is refused unless
        ``any_wrap_method`` (musclefit's ellipsoid wrap is one algorithm, the shortest planar
        section, close to OpenSim's hybrid; see :mod:`musclefit.wrapping.single`).
        Ranges are as in the file (indices into the PathPointSet).
        """
        from ..wrapping.path import WrapSpec

        m = self._muscle(muscle)
        out = []
        for pw in m.wraps:
            w = self._wrap(pw.object)
            where = f"{self.model.path}: muscle {m.name!r} wrap {w.name!r} ({w.type})"
            if not w.active:
                continue
            if w.type == "sphere":
                dims = (float(w.radius),)
            elif w.type == "cylinder":
                dims = (float(w.radius), float(w.length))
            elif w.type == "ellipsoid":
                dims = tuple(float(x) for x in w.dimensions)
                if pw.method != "hybrid" and not any_wrap_method:
                    raise ModelFileError(f"{where}: PathWrap method {pw.method!r} is not reproduced (musclefit "
                                         "wraps ellipsoids along the shortest planar section, close to 'hybrid'); "
                                         "pass any_wrap_method=True to accept that")
            else:
                raise ModelFileError(f"{where}: wrap type {w.type!r} is not supported by musclefit.wrapping")
            R, o = self.wrap_pose(w, poses)
            out.append(WrapSpec(name=w.name, kind=w.type, dimensions=dims, quadrant=w.quadrant, R=R, o=o,
                                owner=w.body, range=tuple(pw.range)))
        return out

    @staticmethod
    def _remap_wraps(specs, active_idx: list[int], n_all: int):
        """Wraps for a path of the active points ``active_idx`` (OpenSim's rule for ranges:
        first active point at/after start, last active point at/before end)."""
        from dataclasses import replace

        out = []
        for s in specs:
            start = 0 if s.range[0] < 1 else s.range[0] - 1
            end = n_all - 1 if s.range[1] < 1 else s.range[1] - 1
            inside = [k for k, i in enumerate(active_idx) if start <= i <= end]
            if not inside:
                break  # OpenSim returns from applyWrapObjects: no later wrap is applied either
            if inside[-1] == inside[0]:
                continue  # a single active point: no segment to wrap
            out.append(replace(s, range=(inside[0] + 1, inside[-1] + 1)))
        return out

    def muscle_path(self, muscle: Muscle | str, q=None, poses: dict | None = None, cylinder_method: str = "exact",
                    passes: int | None = None, any_wrap_method: bool = False):
        """The wrapped :class:`musclefit.wrapping.PathGeometry` of a muscle (see :func:`musclefit.wrapping.wrap_path`).

        Only for a path whose set of active points does not depend on ``q`` (no
        ConditionalPathPoint driven by an input); otherwise use :meth:`muscle_length`.
        """
        from ..wrapping import wrap_path

        m = self._muscle(muscle)
        poses = self._poses_or(q if q is not None else self.default_q(), poses)
        pts = self.path_points(m, q, poses)
        if any(not isinstance(p.active, float) for p in pts):
            raise ModelFileError(f"{self.model.path}: muscle {m.name!r} has a ConditionalPathPoint driven by an "
                                 "input coordinate; its path changes with q: use muscle_length")
        act = [p for p in pts if p.active == 1.0]
        specs = self._remap_wraps(self.wrap_specs(m, poses, any_wrap_method), [p.index for p in act], len(pts))
        return wrap_path([p.position for p in act], [p.body for p in act], specs, passes=passes,
                         cylinder_method=cylinder_method)

    def muscle_length(self, muscle: Muscle | str, q=None, poses: dict | None = None, cylinder_method: str = "exact",
                      passes: int | None = None, any_wrap_method: bool = False):
        """Muscle-tendon (geometry path) length, with musclefit's wrapping.

        A ConditionalPathPoint driven by an input makes the path a choice between paths
        (one per pattern of active points, at most 2^4), selected by ``if_else`` on its
        activity. ``cylinder_method="opensim"`` reproduces OpenSim 4's single-wrap cylinder
        shortcut (see :func:`musclefit.wrapping.wrap_path`).
        """
        from ..wrapping import wrap_path

        m = self._muscle(muscle)
        poses = self._poses_or(q if q is not None else self.default_q(), poses)
        pts = self.path_points(m, q, poses)
        specs = self.wrap_specs(m, poses, any_wrap_method)
        sym = [p for p in pts if not isinstance(p.active, float)]
        if len(sym) > _MAX_CONDITIONAL:
            raise ModelFileError(f"{self.model.path}: muscle {m.name!r} has {len(sym)} ConditionalPathPoints driven "
                                 f"by inputs; at most {_MAX_CONDITIONAL} are supported")
        cases = []  # (condition, length) per pattern of the symbolic activities
        for pattern in itertools.product((1.0, 0.0), repeat=len(sym)):
            on = {p.index: a for p, a in zip(sym, pattern)}
            act = [p for p in pts if on.get(p.index, p.active) == 1.0]
            if len(act) < 2:
                if not sym:
                    raise ModelFileError(f"{self.model.path}: muscle {m.name!r} has fewer than 2 active points")
                L = ca.DM(np.nan)  # OpenSim has no path either
            else:
                geo = wrap_path([p.position for p in act], [p.body for p in act],
                                self._remap_wraps(specs, [p.index for p in act], len(pts)),
                                passes=passes, cylinder_method=cylinder_method)
                L = geo.length
            cond = 1.0
            for p, a in zip(sym, pattern):
                cond = cond * (p.active if a == 1.0 else 1.0 - p.active)
            cases.append((cond, L))
        total = cases[-1][1]
        for cond, L in reversed(cases[:-1]):
            total = ca.if_else(cond > 0.5, L, total)
        return total

    def point_constraint_errors(self, poses: dict) -> dict:
        """``{name: x_1 - x_2}`` (3x1, ground) of every PointConstraint: the two points' gap."""
        out = {}
        for c in self.model.constraints:
            if c.type != "PointConstraint":
                continue
            d = c.data
            out[c.name] = (self.point(d["body_1"], d["location_body_1"], poses)
                           - self.point(d["body_2"], d["location_body_2"], poses))
        return out

    # -- numeric convenience --------------------------------------------------------
    def poses_function(self) -> ca.Function:
        """Cached ``casadi.Function`` ``q -> R_<body>, p_<body>`` for every body (SX)."""
        if "poses" not in self._functions:
            q = ca.SX.sym("q", self.n_q)
            P = self.poses(q)
            outs, names = [], []
            for b in self._order:
                outs += [P[b][0], P[b][1]]
                names += [f"R_{b}", f"p_{b}"]
            self._functions["poses"] = ca.Function("osim_poses", [q], outs, ["q"], names)
        return self._functions["poses"]

    def evaluate_poses(self, q_numeric) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Numeric poses: ``{body: (R (3, 3), p (3,))}`` for one ``q`` (n_q,), or
        ``{body: (R (N, 3, 3), p (N, 3))}`` for N postures ``(N, n_q)``. Ground included."""
        q = np.asarray(q_numeric, dtype=float)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        if q2.ndim != 2 or q2.shape[1] != self.n_q:
            raise ValueError(f"q must have shape ({self.n_q},) or (N, {self.n_q}), got {q.shape}")
        f = self.poses_function()
        res = f.map(q2.shape[0])(q2.T) if q2.shape[0] > 1 else f(q2.T)
        if not isinstance(res, (list, tuple)):
            res = [res]
        N = q2.shape[0]
        out: dict = {}
        for k, b in enumerate(self._order):
            R = np.array(res[2 * k], dtype=float)          # (3, 3N): N blocks side by side
            out[b] = (R.reshape(3, N, 3).transpose(1, 0, 2), np.array(res[2 * k + 1], dtype=float).reshape(3, N).T)
        out = {"ground": (np.tile(np.eye(3), (N, 1, 1)), np.zeros((N, 3))), **out}
        if single:
            out = {b: (R[0], p[0]) for b, (R, p) in out.items()}
        return out
