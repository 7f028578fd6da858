"""The symbolic four-bone shoulder model (CasADi), built once per model and cached.

Bones: thorax (fixed: the reference frame of everything below), clavicle, scapula,
humerus; the ulna, radius and hand are carried rigidly by the humerus at a given elbow
flexion and forearm pronation. SC, AC and GH are ball joints; the joint centre of each is
the origin of the distal bone.

A posture is given either as the orientations of the three moving bones relative to the
thorax (3x3 rotation matrices ``R_clavicle``, ``R_scapula``, ``R_humerus``, bone frame to
thorax frame) or as the model's coordinates (DAS4's SC_y, SC_z, SC_x, AC_y, AC_z, AC_x,
GH_y, GH_z, GH_yy: each joint a sequence of rotations about moving axes), plus the elbow
flexion and forearm pronation (rad).

Functions (``casadi.Function`` with named inputs and outputs, see :class:`ShoulderModel`):

``orientations(q)``
    model coordinates -> ``R_clavicle, R_scapula, R_humerus``.
``geometry(R_clavicle, R_scapula, R_humerus, elbow, pronation)``
    ``L`` (n) muscle-tendon lengths; ``W`` (18 x n): the wrench of each element at unit
    tension on clavicle, scapula and humerus (force, then moment about the bone's proximal
    joint centre, all in the thorax frame): rows 0-2 force on the clavicle, 3-5 its moment
    about SC, 6-8 / 9-11 the scapula about AC, 12-14 / 15-17 the humerus (with forearm and
    hand) about GH; ``origins`` (3 x 3: SC, AC, GH centres), ``com`` (3 x 4: centres of mass of
    clavicle, scapula, humerus, forearm+hand), ``points`` (3 x P): every path point and
    tangent point, for drawing.
``lengths(q, elbow, pronation)`` and ``moment_arms(q, elbow, pronation)``
    ``L`` and ``-dL/dq`` (n x 9), as OpenSim's ``computeMomentArm``.

The lengthening velocity needs no q-derivative (which is singular at GH_z = 0): by virtual
power, ``dL/dt = -sum_b (F_b . v_b + M_b . omega_b)`` with the unit-tension wrench of ``W``
and the bones' twists; see :func:`musclefit.model.shoulder.ShoulderModel.lengthening_velocity`.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ModelFileError
from ..spatial import ca_axis_angle, rot_xyz
from .spec import ModelSpec, MuscleSpec

MOVING = ("clavicle", "scapula", "humerus")
# bones whose points move with the humerus for equilibrium (rigid forearm and hand)
OWNER = {"thorax": "thorax", "clavicle": "clavicle", "scapula": "scapula", "humerus": "humerus",
         "ulna": "humerus", "radius": "humerus", "hand": "humerus"}


def muscle_groups(muscles) -> dict[str, tuple[str, ...]]:
    """Group name -> its elements' names, in the order of ``muscles``."""
    out: dict[str, list[str]] = {}
    for m in muscles:
        out.setdefault(m.group, []).append(m.name)
    return {k: tuple(v) for k, v in out.items()}


@dataclass(frozen=True)
class BonePoses:
    """Symbolic poses of every bone (rotation to thorax, origin in thorax)."""

    R: dict
    o: dict


@dataclass(frozen=True, eq=False)
class ShoulderModel:
    """An immutable shoulder model: its specification, element set and CasADi functions.

    Build with :func:`musclefit.load_model`. Never mutated; per-frame state is passed in.
    """

    spec: ModelSpec
    muscles: tuple[MuscleSpec, ...]
    functions: dict = field(repr=False)
    build_time: float = 0.0
    cache_key: str = ""

    def __post_init__(self):
        if isinstance(self.functions, ModelFunctions) and self.functions.spec is None:
            self.functions.spec = self.spec

    def __repr__(self) -> str:
        sp = self.spec
        return (f"<ShoulderModel {sp.name!r}: {self.n_elements} muscle elements in {len(self.groups)} groups, "
                f"bones {', '.join(self.bones)}, parameter set {sp.parameter_set} "
                f"({sp.specific_tension:g} N/cm^2, total F0 {self.F0.sum():.0f} N); from {Path(sp.path).name}>")

    # -- names and parameters -------------------------------------------------------
    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def element_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    @property
    def n_elements(self) -> int:
        return len(self.muscles)

    @property
    def bones(self) -> tuple[str, ...]:
        return ("thorax",) + MOVING

    @property
    def evaluator(self):
        """What evaluating this model keeps (maps per size, the compiled geometry):
        :class:`musclefit.model.evaluator.Evaluator`."""
        from .evaluator import evaluator_of

        return evaluator_of(self)

    @property
    def topology(self):
        """The segments and reactions of the equilibrium (:mod:`musclefit.model.topology`)."""
        return self.spec.topology

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(c for j in ("SC", "AC", "GH") for c in self.spec.joints[j].coordinates)

    @property
    def groups(self) -> dict[str, tuple[str, ...]]:
        return muscle_groups(self.muscles)

    def parameters(self):
        """Muscle parameters as a pandas DataFrame (one row per element, SI units)."""
        import pandas as pd

        return pd.DataFrame({
            "element": [m.name for m in self.muscles],
            "group": [m.group for m in self.muscles],
            "part": [m.part for m in self.muscles],
            "source_part": [m.source_part for m in self.muscles],
            "F0_N": [m.max_isometric_force for m in self.muscles],
            "pcsa_cm2": [m.pcsa_cm2 for m in self.muscles],
            "mass_kg": [m.mass_kg for m in self.muscles],
            "LoM_m": [m.optimal_fiber_length for m in self.muscles],
            "LsT_m": [m.tendon_slack_length for m in self.muscles],
            "pennation_rad": [m.pennation_angle for m in self.muscles],
        }).set_index("element")

    @property
    def F0(self) -> np.ndarray:
        return np.array([m.max_isometric_force for m in self.muscles])

    @property
    def LoM(self) -> np.ndarray:
        return np.array([m.optimal_fiber_length for m in self.muscles])

    @property
    def LsT(self) -> np.ndarray:
        return np.array([m.tendon_slack_length for m in self.muscles])

    @property
    def pennation(self) -> np.ndarray:
        return np.array([m.pennation_angle for m in self.muscles])

    @property
    def pcsa(self) -> np.ndarray:
        return np.array([m.pcsa_cm2 for m in self.muscles])

    def default_coordinates(self) -> np.ndarray:
        return np.concatenate([self.spec.joints[j].default for j in ("SC", "AC", "GH")])

    def reference_coordinates(self) -> np.ndarray:
        ref = self.spec.reference_posture
        return np.array([ref[c] for c in self.coordinate_names])

    def coordinate_ranges(self) -> np.ndarray:
        return np.vstack([self.spec.joints[j].range for j in ("SC", "AC", "GH")])

    # -- numeric evaluation ---------------------------------------------------------
    def orientations(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bone rotation matrices (to thorax) at model coordinates ``q`` (9,)."""
        out = self.functions["orientations"](q=np.asarray(q, float))
        return tuple(np.array(out[k]) for k in ("R_clavicle", "R_scapula", "R_humerus"))

    def _posture_args(self, q=None, R=None, elbow=None, pronation=None) -> dict:
        if R is None:
            if q is None:
                q = self.default_coordinates()
            R = self.orientations(q)
        f = self.spec.forearm
        return dict(R_clavicle=np.asarray(R[0], float), R_scapula=np.asarray(R[1], float),
                    R_humerus=np.asarray(R[2], float),
                    elbow=f.default_elbow_flexion if elbow is None else float(elbow),
                    pronation=f.default_pronation if pronation is None else float(pronation))

    def evaluate(self, q=None, R=None, elbow=None, pronation=None) -> dict[str, np.ndarray]:
        """Evaluate ``geometry`` at one posture (coordinates ``q`` or orientations ``R``)."""
        out = self.functions["geometry"](**self._posture_args(q, R, elbow, pronation))
        return {k: np.array(v) for k, v in out.items()}

    def muscle_lengths(self, q=None, R=None, elbow=None, pronation=None) -> np.ndarray:
        """Muscle-tendon lengths (m) of every element at one posture."""
        return self.evaluate(q, R, elbow, pronation)["L"].ravel()

    def moment_arms(self, q, elbow=None, pronation=None) -> np.ndarray:
        """``-dL/dq`` (m/rad), n_elements x 9, at model coordinates ``q``."""
        f = self.spec.forearm
        out = self.functions["moment_arms"](q=np.asarray(q, float),
                                            elbow=f.default_elbow_flexion if elbow is None else elbow,
                                            pronation=f.default_pronation if pronation is None else pronation)
        return np.array(out["moment_arms"])

    def lines_of_action(self, q=None, R=None, elbow=None, pronation=None) -> np.ndarray:
        """Unit-tension wrench (18 x n) of every element on clavicle, scapula, humerus."""
        return self.evaluate(q, R, elbow, pronation)["W"]

    @staticmethod
    def lengthening_velocity(W: np.ndarray, omega: np.ndarray, origin_velocity: np.ndarray) -> np.ndarray:
        """``dL/dt`` of every element from the unit-tension wrench and the bones' twists.

        Parameters
        ----------
        W : (18, n)
            From ``geometry``: per bone b, force F_b and moment M_b about its joint centre.
        omega : (3, 3)
            Angular velocities (rad/s, thorax frame) of clavicle, scapula, humerus (rows).
        origin_velocity : (3, 3)
            Velocities (m/s) of the joint centres SC, AC, GH (rows).

        Notes
        -----
        The power a unit tension delivers to the bones is ``-dL/dt``:
        ``dL/dt = -sum_b (F_b . v_b + M_b . omega_b)``.
        """
        W = np.asarray(W)
        out = np.zeros(W.shape[1])
        for b in range(3):
            out -= origin_velocity[b] @ W[6 * b:6 * b + 3] + omega[b] @ W[6 * b + 3:6 * b + 6]
        return out


# --------------------------------------------------------------------------- building
def _poses(spec: ModelSpec, Rc, Rs, Rh, elbow, pronation) -> BonePoses:
    j = spec.joints
    f = spec.forearm
    o_sc = ca.DM(j["SC"].location)
    o_ac = o_sc + Rc @ ca.DM(j["AC"].location)
    o_gh = o_ac + Rs @ ca.DM(j["GH"].location)
    Ru = Rh @ ca_axis_angle(f.elbow_axis, elbow)
    o_u = o_gh + Rh @ ca.DM(f.elbow_location)
    Rr = Ru @ ca_axis_angle(f.pronation_axis, pronation)
    o_r = o_u + Ru @ ca.DM(f.pronation_location)
    R = {"thorax": ca.DM.eye(3), "clavicle": Rc, "scapula": Rs, "humerus": Rh, "ulna": Ru, "radius": Rr, "hand": Rr}
    o = {"thorax": ca.DM.zeros(3), "clavicle": o_sc, "scapula": o_ac, "humerus": o_gh, "ulna": o_u, "radius": o_r,
         "hand": o_r}
    return BonePoses(R, o)


def _coords_to_R(spec: ModelSpec, q):
    Rs_ = []
    k = 0
    R = ca.DM.eye(3)
    for jn in ("SC", "AC", "GH"):
        js = spec.joints[jn]
        Rj = ca.DM.eye(3)
        for axis in js.axes:
            Rj = Rj @ ca_axis_angle(axis, q[k])
            k += 1
        R = R @ Rj
        Rs_.append(R)
    return Rs_


def _wrap_specs_for(spec: ModelSpec, m: MuscleSpec, poses: BonePoses) -> list:
    from ..wrapping.path import WrapSpec as WrapPathSpec

    out = []
    for name, rng in m.wraps:
        w = spec.wraps[name]
        Rw = poses.R[w.bone] @ ca.DM(rot_xyz(w.rotation))
        ow = poses.o[w.bone] + poses.R[w.bone] @ ca.DM(w.translation)
        if w.type == "sphere":
            dims = (w.radius,)
        elif w.type == "cylinder":
            dims = (w.radius, w.length)
        else:
            dims = tuple(w.dimensions)
        out.append(WrapPathSpec(name=name, kind=w.type, dimensions=dims, quadrant=w.quadrant, R=Rw, o=ow,
                                owner=OWNER[w.bone], range=tuple(rng)))
    return out


def _muscle_path(spec: ModelSpec, m: MuscleSpec, poses: BonePoses, cylinder_method: str = "exact"):
    """Length, straight segments (a, owner_a, b, owner_b) and drawing points of one element."""
    from ..wrapping import wrap_path

    pts = [poses.o[b] + poses.R[b] @ ca.DM(p) for b, p in m.points]
    owners = [OWNER[b] for b, _ in m.points]
    geom = wrap_path(pts, owners, _wrap_specs_for(spec, m, poses), cylinder_method=cylinder_method)
    return geom


def _cross(a, b):
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def build_functions(spec: ModelSpec, muscles: tuple[MuscleSpec, ...], cylinder_method: str = "exact") -> dict:
    """Build the named CasADi functions of a model (see the module docstring).

    ``cylinder_method``: ``"exact"`` (default) wraps cylinders along the taut helix;
    ``"opensim"`` reproduces OpenSim 4's single-wrap cylinder shortcut (OpenSim's lengths to
    1e-4 mm, but for its misreported counter-clockwise long wraps; the shortcut is up to
    3 mm longer than the taut path on short wraps of DAS4's infraspinatus and teres minor),
    for cross-checks.
    """
    q = ca.SX.sym("q", 9)
    Rq = _coords_to_R(spec, q)
    f_or = ca.Function("orientations", [q], Rq, ["q"], ["R_clavicle", "R_scapula", "R_humerus"])

    Rc = ca.SX.sym("R_clavicle", 3, 3)
    Rs = ca.SX.sym("R_scapula", 3, 3)
    Rh = ca.SX.sym("R_humerus", 3, 3)
    el = ca.SX.sym("elbow")
    pr = ca.SX.sym("pronation")
    poses = _poses(spec, Rc, Rs, Rh, el, pr)
    centres = {"clavicle": poses.o["clavicle"], "scapula": poses.o["scapula"], "humerus": poses.o["humerus"]}
    Ls, cols, draw = [], [], []
    for m in muscles:
        for b, _ in m.points:
            if b not in OWNER:
                raise ModelFileError(f"{spec.path}: muscle {m.name!r}: unknown bone {b!r}")
        geom = _muscle_path(spec, m, poses, cylinder_method)
        Ls.append(geom.length)
        wrench = {b: [ca.SX.zeros(3), ca.SX.zeros(3)] for b in MOVING}
        for a, oa, bpt, ob in geom.segments:
            d = bpt - a
            u = d / ca.sqrt(ca.dot(d, d))
            for p, own, sgn in ((a, oa, 1.0), (bpt, ob, -1.0)):
                if own in wrench:
                    wrench[own][0] = wrench[own][0] + sgn * u
                    wrench[own][1] = wrench[own][1] + sgn * _cross(p - centres[own], u)
        cols.append(ca.vertcat(*[ca.vertcat(wrench[b][0], wrench[b][1]) for b in MOVING]))
        for seg in geom.segments:
            draw.append(seg[0])
            draw.append(seg[2])
    L = ca.vertcat(*Ls)
    W = ca.horzcat(*cols)
    origins = ca.horzcat(poses.o["clavicle"], poses.o["scapula"], poses.o["humerus"])
    com = []
    for b in MOVING:
        com.append(poses.o[b] + poses.R[b] @ ca.DM(spec.bones[b].com))
    # forearm + hand lumped centre of mass
    mf = sum(spec.bones[b].mass for b in ("ulna", "radius", "hand"))
    cf = sum(spec.bones[b].mass * (poses.o[b] + poses.R[b] @ ca.DM(spec.bones[b].com)) for b in ("ulna", "radius", "hand"))
    com.append(cf / mf)
    f_geo = ca.Function("geometry", [Rc, Rs, Rh, el, pr],
                        [L, W, origins, ca.horzcat(*com), ca.horzcat(*draw)],
                        ["R_clavicle", "R_scapula", "R_humerus", "elbow", "pronation"],
                        ["L", "W", "origins", "com", "points"])
    return ModelFunctions({"orientations": f_or, "geometry": f_geo})


FRAME_DATA = ("centres", "com", "hand_com", "contact_points", "contact_normals", "conoid", "glenoid_axes",
              "I_clavicle", "I_scapula", "I_arm")


def build_frame_data(spec: ModelSpec) -> ca.Function:
    """``frame_data(R_clavicle, R_scapula, R_humerus, elbow, pronation)``: every per-frame
    quantity of the statics besides the muscles' (thorax frame):

    ``centres`` (3 x 3: SC, AC, GH), ``com`` (3 x 4: clavicle, scapula, humerus, forearm and
    hand lumped), ``hand_com`` (where the hand load acts), ``contact_points`` and
    ``contact_normals`` (3 x m: the scapulothoracic contact points and the thorax ellipsoid's
    outward normal there), ``conoid`` (3 x 2: origin on the clavicle, insertion on the
    scapula), ``glenoid_axes`` (3 x 3, rows x, y, z of the glenoid frame), ``I_clavicle``,
    ``I_scapula`` (about their centres of mass) and ``I_arm`` (humerus, forearm and hand
    about their common centre of mass, without the hand load).
    """
    Rc = ca.SX.sym("R_clavicle", 3, 3)
    Rs = ca.SX.sym("R_scapula", 3, 3)
    Rh = ca.SX.sym("R_humerus", 3, 3)
    el = ca.SX.sym("elbow")
    pr = ca.SX.sym("pronation")
    P = _poses(spec, Rc, Rs, Rh, el, pr)

    def at(bone, local):
        return P.o[bone] + P.R[bone] @ ca.DM(local)

    centres = ca.horzcat(P.o["clavicle"], P.o["scapula"], P.o["humerus"])
    com = {b: at(b, spec.bones[b].com) for b in ALL_MOVING}
    mf = sum(spec.bones[b].mass for b in ("ulna", "radius", "hand"))
    cf = sum(spec.bones[b].mass * com[b] for b in ("ulna", "radius", "hand")) / mf
    pts = [at("scapula", p) for p in spec.contact_points.values()]
    c, r = ca.DM(spec.ellipsoid_centre), ca.DM(spec.ellipsoid_radii)
    nrm = []
    for p in pts:
        g = (p - c) / r ** 2
        nrm.append(g / ca.norm_2(g))
    z = Rs @ ca.DM(spec.glenoid_normal)
    y = Rs @ ca.DM(spec.glenoid_superior)
    axes = ca.horzcat(_cross(y, z), y, z).T

    def inertia(b):
        return P.R[b] @ ca.DM(spec.bones[b].inertia) @ P.R[b].T

    arm = ("humerus", "ulna", "radius", "hand")
    m0 = sum(spec.bones[b].mass for b in arm)
    c0 = sum(spec.bones[b].mass * com[b] for b in arm) / m0
    I_arm = ca.SX.zeros(3, 3)
    for b in arm:
        d = com[b] - c0
        I_arm = I_arm + inertia(b) + spec.bones[b].mass * (ca.dot(d, d) * ca.DM.eye(3) - d @ d.T)
    outs = [centres, ca.horzcat(com["clavicle"], com["scapula"], com["humerus"], cf), com["hand"],
            ca.horzcat(*pts) if pts else ca.SX(3, 0), ca.horzcat(*nrm) if nrm else ca.SX(3, 0),
            ca.horzcat(at("clavicle", spec.conoid_origin), at("scapula", spec.conoid_insertion)), axes,
            inertia("clavicle"), inertia("scapula"), I_arm]
    return ca.Function("frame_data", [Rc, Rs, Rh, el, pr], outs,
                       ["R_clavicle", "R_scapula", "R_humerus", "elbow", "pronation"], list(FRAME_DATA))


ALL_MOVING = ("clavicle", "scapula", "humerus", "ulna", "radius", "hand")


class ModelFunctions(dict):
    """The model's named CasADi functions; ``lengths`` and ``moment_arms`` (a Jacobian,
    larger than ``geometry`` itself) are built from ``geometry`` on first use, and
    ``frame_data`` (:func:`build_frame_data`, small) from the model's specification.

    ``lazy``: functions read from the cache only when first asked for (``geometry``, most
    of the cache file: 0.1 s that a run on the compiled geometry does not need), each with
    the function that rebuilds it should CasADi refuse the cached bytes then."""

    spec: ModelSpec | None = None

    def __init__(self, funcs=(), lazy: dict | None = None, rebuild=None):
        super().__init__(funcs)
        self._lazy = dict(lazy or {})
        self._rebuild = rebuild

    def __missing__(self, key):
        if key in self._lazy:
            unpack = self._lazy.pop(key)
            try:
                self[key] = unpack()
            except Exception as e:  # checked bytes CasADi still refuses (a CasADi bug): rebuild
                if self._rebuild is None:
                    raise
                import warnings
                warnings.warn(f"musclefit: cached model function {key!r} could not be read ({e}); rebuilt",
                              stacklevel=2)
                self[key] = self._rebuild()[key]
            return self[key]
        if key == "frame_data" and self.spec is not None:
            self["frame_data"] = build_frame_data(self.spec)
            return self["frame_data"]
        if key not in ("lengths", "moment_arms"):
            raise KeyError(key)
        q = ca.SX.sym("q", 9)
        el = ca.SX.sym("elbow")
        pr = ca.SX.sym("pronation")
        R = self["orientations"](q)
        Lq = self["geometry"](R[0], R[1], R[2], el, pr)[0]
        self["lengths"] = ca.Function("lengths", [q, el, pr], [Lq], ["q", "elbow", "pronation"], ["L"])
        self["moment_arms"] = ca.Function("moment_arms", [q, el, pr], [-ca.jacobian(Lq, q)],
                                          ["q", "elbow", "pronation"], ["moment_arms"])
        return self[key]


def spec_hash(spec_path: str, elements: str, cylinder_method: str = "exact") -> str:
    h = hashlib.sha256()
    h.update(Path(spec_path).read_bytes())
    h.update(elements.encode())
    h.update(cylinder_method.encode())
    from .. import __version__

    h.update(__version__.encode())
    # the code that builds the functions is part of the key too: a changed wrapping or
    # geometry module must never be served an old cached build
    pkg = Path(__file__).resolve().parents[1]
    for src in sorted([pkg / "model" / "shoulder.py", pkg / "osim.py", pkg / "spatial.py",
                       *(pkg / "wrapping").glob("*.py")]):
        h.update(src.read_bytes())
    import casadi

    h.update(casadi.__version__.encode())
    return h.hexdigest()[:16]
