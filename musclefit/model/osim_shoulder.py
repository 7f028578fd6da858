"""Any OpenSim shoulder model, read straight from its ``.osim`` file, solved by the same statics.

:func:`load_osim_model` reads the file with :func:`musclefit.osim.read_osim`, builds its
kinematics symbolically (:class:`musclefit.model.osim_kinematics.OsimKinematics`: every
CustomJoint, the ScapulothoracicJoint, moving path points, the wrap objects) and derives
the equilibrium's topology from its joints and constraints:

- **Bones.** Thorax, clavicle, scapula, humerus, ulna, radius and hand are found by name
  (``thorax``, ``clav``, ``scap``, ``humer``, ``ulna``, ``radius``, ``hand``; give
  ``bodies=`` to name them). Ulna, radius and hand are carried by the humerus at the
  frame's elbow and forearm angles (one coordinate each), as in musclefit's own models.
- **Segments.** Clavicle, scapula and humerus (with forearm and hand): 18 equations,
  written in the thorax frame; the thorax is the reference body (its own motion only turns
  gravity).
- **Reactions,** from each bone's joint, by the motions it allows: the twists of the
  child relative to the parent per unit of each coordinate, ``J`` (6 x dof), at the
  joint centre (the child frame's origin). A joint that only turns about a fixed centre
  with three coordinates is a ``ball`` (three forces); with fewer, a ``constraint`` of
  three forces and the moments orthogonal to the axes it turns about; any other joint (a
  ScapulothoracicJoint, a joint with translations) a ``constraint`` whose unknowns are the
  components of the wrench that does no work on any motion it allows (``6 - dof`` of
  them, the null space of ``J^T``, in a basis that follows the posture continuously).
  A PointConstraint between two of the bones is a ``ball`` at the point.
- **Moment references:** the clavicle's joint centre, the scapula's point constraint
  with the clavicle (else its joint centre), the humerus's joint centre.
- **Glenoid.** A model file has none; by default its frame is built as for DAS4 from the
  scapula's AA, TS and AI markers and the Delft cadaver glenoid direction
  (:mod:`musclefit.model.convert`), or given by ``glenoid=`` (normal and superior
  direction in the scapula frame). Without either the model is refused, with what to do.
- **Muscles:** every muscle (``Muscle`` or ``PathActuator``) with its F0, optimal fibre
  length, tendon slack length and pennation from the file; PCSA = F0 / 30 N/cm^2 (seed
  001's specific tension, which only the stress criteria use), mass from PCSA and
  optimal fibre length at 1.0576 g/cm^3. Groups are the names before the last ``_``.

Refused, each with the joint, constraint or body named: a bone joined to the thorax or
clavicle other than through the chain above, a weld between two shoulder bones, a
CoordinateCouplerConstraint (its coupled coordinates are not the statics' unknowns),
more than one coordinate at the elbow or forearm, a muscle point on a body that is not a
model bone.

Inputs of the model's functions are its own coordinates ``q`` (the shoulder coordinates
of :attr:`OsimShoulderModel.coordinate_names` followed by the elbow and forearm ones);
motions are its IK ``.mot`` files (the thorax coordinates in them turn gravity).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ModelFileError, MotionDataError
from .spec import Bone, ForearmSpec, ModelSpec, MuscleSpec
from .topology import Reaction, Segment, Topology, check_topology

SIGMA = 30.0  # N/cm^2 (seed 001)
RHO = 1.0576  # g/cm^3
ROLE_HINTS = {"thorax": ("thorax",), "clavicle": ("clav",), "scapula": ("scap",), "humerus": ("humer",),
              "ulna": ("ulna",), "radius": ("radius",), "hand": ("hand",)}
ROLES = tuple(ROLE_HINTS)
CARRIED = ("ulna", "radius", "hand")


def _find_bodies(osim, given: dict | None) -> dict[str, str]:
    names = list(osim.bodies)
    out = dict(given or {})
    for role, hints in ROLE_HINTS.items():
        if role in out:
            if out[role] not in osim.bodies:
                raise ModelFileError(f"{osim.path}: bodies[{role!r}] = {out[role]!r} is not a body of the model "
                                     f"({', '.join(names)})")
            continue
        found = [b for b in names if any(h in b.lower() for h in hints)]
        if len(found) != 1:
            raise ModelFileError(f"{osim.path}: cannot tell which body is the {role} ({'none' if not found else ', '.join(found)} "
                                 f"match); name it with bodies={{{role!r}: ...}}")
        out[role] = found[0]
    return out


def _vee(M):
    return ca.vertcat(M[2, 1], M[0, 2], M[1, 0])


class OsimShoulderModel:
    """A shoulder model built from an OpenSim file (see the module docstring). Immutable;
    per-frame state is passed in. Duck-types :class:`musclefit.model.shoulder.ShoulderModel`
    where the pipeline needs it (names, parameters, ``functions``, ``topology``)."""

    def __init__(self, spec: ModelSpec, muscles, functions: dict, kin, bodies: dict, roles: dict,
                 coordinate_names: tuple, forearm_coordinates: tuple, thorax_coordinates: tuple, build_time: float):
        self.spec = spec
        self.muscles = tuple(muscles)
        self.functions = functions
        self.kinematics = kin
        self.body_map = bodies
        self.roles = roles
        self._coords = tuple(coordinate_names)
        self.forearm_coordinates = tuple(forearm_coordinates)
        self.thorax_coordinates = tuple(thorax_coordinates)
        self.build_time = build_time
        self.cache_key = ""

    def __repr__(self) -> str:
        return (f"<OsimShoulderModel {self.name!r}: {self.n_elements} muscles, reactions "
                f"{', '.join(r.name for r in self.topology.reactions)}; from {Path(self.spec.path).name}>")

    # names and parameters, as ShoulderModel
    name = property(lambda self: self.spec.name)
    topology = property(lambda self: self.spec.topology)
    element_names = property(lambda self: tuple(m.name for m in self.muscles))
    n_elements = property(lambda self: len(self.muscles))
    bones = property(lambda self: ("thorax", "clavicle", "scapula", "humerus"))
    F0 = property(lambda self: np.array([m.max_isometric_force for m in self.muscles]))
    LoM = property(lambda self: np.array([m.optimal_fiber_length for m in self.muscles]))
    LsT = property(lambda self: np.array([m.tendon_slack_length for m in self.muscles]))
    pennation = property(lambda self: np.array([m.pennation_angle for m in self.muscles]))
    pcsa = property(lambda self: np.array([m.pcsa_cm2 for m in self.muscles]))

    @property
    def groups(self) -> dict[str, tuple[str, ...]]:
        from .shoulder import muscle_groups

        return muscle_groups(self.muscles)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """The shoulder coordinates (inputs of ``geometry`` before the forearm's)."""
        return self._coords

    @property
    def input_names(self) -> tuple[str, ...]:
        return self._coords + self.forearm_coordinates

    def default_coordinates(self) -> np.ndarray:
        c = self.kinematics.model.coordinates()
        return np.array([c[n].default for n in self._coords])

    def coordinate_ranges(self) -> np.ndarray:
        c = self.kinematics.model.coordinates()
        return np.array([c[n].range for n in self._coords])

    def parameters(self):
        import pandas as pd

        return pd.DataFrame({"element": list(self.element_names), "group": [m.group for m in self.muscles],
                             "F0_N": self.F0, "pcsa_cm2": self.pcsa, "LoM_m": self.LoM, "LsT_m": self.LsT,
                             "pennation_rad": self.pennation}).set_index("element")

    # numeric evaluation
    def _full_q(self, q=None, elbow=None, pronation=None) -> np.ndarray:
        q = self.default_coordinates() if q is None else np.asarray(q, float)
        fc = self.kinematics.model.coordinates()
        el = fc[self.forearm_coordinates[0]].default if elbow is None else float(elbow)
        pr = fc[self.forearm_coordinates[1]].default if pronation is None else float(pronation)
        return np.r_[q, el, pr]

    def evaluate(self, q=None, elbow=None, pronation=None) -> dict[str, np.ndarray]:
        out = self.functions["geometry"](q=self._full_q(q, elbow, pronation))
        return {k: np.array(v) for k, v in out.items()}

    def muscle_lengths(self, q=None, elbow=None, pronation=None) -> np.ndarray:
        return self.evaluate(q, elbow, pronation)["L"].ravel()

    def moment_arms(self, q, elbow=None, pronation=None) -> np.ndarray:
        """``-dL/dq`` (n_elements x shoulder coordinates), as OpenSim's ``computeMomentArm``."""
        def build():
            x = ca.SX.sym("q", len(self.input_names))
            L = self.functions["geometry"](q=x)["L"]
            return ca.Function("moment_arms", [x], [-ca.jacobian(L, x)[:, :len(self._coords)]], ["q"], ["moment_arms"])

        f = self.evaluator.cached(("moment_arms",), build)
        return np.array(f(self._full_q(q, elbow, pronation)))

    @property
    def evaluator(self):
        from .evaluator import evaluator_of

        return evaluator_of(self)

    def frames_from_motion(self, motion, hand_load_kg=None):
        """:class:`musclefit.statics.Frames` of a motion of this model's coordinates."""
        from ..statics import Frames

        have = motion.coordinates or {}
        missing = [c for c in self.input_names if c not in have]
        if missing:
            raise MotionDataError(f"{motion.source}: coordinates {', '.join(missing)} of model {self.name} are not in "
                                  f"the file; give an inverse-kinematics .mot of this model")
        n = motion.n_frames
        Q = np.column_stack([np.asarray(have[c], float) for c in self.input_names])
        bad = np.argwhere(~np.isfinite(Q))
        if bad.size:
            raise MotionDataError(f"{motion.source}: coordinate {self.input_names[bad[0][1]]} is not finite in frame "
                                  f"{bad[0][0]}; fill the gap or cut the frame")
        # gravity in the thorax frame, from the thorax coordinates of the file (held at
        # their defaults where the file has none)
        ev = self.evaluator
        if self.thorax_coordinates:
            fo = ev.cached(("thorax", n), lambda: self.functions["thorax"].map(n))
            T = np.column_stack([np.asarray(have.get(c, np.full(n, self.kinematics.model.coordinates()[c].default)),
                                            float) for c in self.thorax_coordinates])
            Rt = fo(T.T).full().reshape(3, n, 3).transpose(1, 0, 2)
        else:
            Rt = np.broadcast_to(np.eye(3), (n, 3, 3))
        g = np.einsum("nji,j->ni", Rt, np.asarray(self.kinematics.model.gravity, float))
        R = ev.cached(("orientations", n), lambda: self.functions["orientations"].map(n))(Q.T)
        R = np.stack([np.asarray(r.full()).reshape(3, n, 3).transpose(1, 0, 2) for r in R], axis=1)
        load = motion.hand_load_kg if hand_load_kg is None else np.full(n, float(hand_load_kg))
        load = np.zeros(n) if load is None else np.asarray(load, float)
        if np.any(~np.isfinite(load)) or np.any(load < 0):
            raise MotionDataError(f"{motion.source}: the hand load must be a mass >= 0 kg in every frame")
        return Frames(R=R, elbow=Q[:, -2].copy(), pronation=Q[:, -1].copy(), hand_load=load, gravity=g,
                      time=np.asarray(motion.time, float), coordinates=Q)


# --------------------------------------------------------------------------- building
def _joint_roles(osim, kin, bodies, q, poses, inputs):
    """Reaction of each shoulder bone's joint, and the point constraint between clavicle and scapula."""
    roles = {}
    inv = {v: k for k, v in bodies.items()}
    names = {"clavicle": "sc", "scapula": None, "humerus": "gh"}
    joint_of = {j.child.body: j for j in osim.joints}
    for bone in ("clavicle", "scapula", "humerus"):
        j = joint_of.get(bodies[bone])
        if j is None:
            raise ModelFileError(f"{osim.path}: body {bodies[bone]!r} ({bone}) has no joint")
        parent = inv.get(j.parent.body)
        allowed = {"clavicle": ("thorax",), "scapula": ("thorax", "clavicle"), "humerus": ("scapula",)}[bone]
        if parent not in allowed:
            raise ModelFileError(f"{osim.path}: joint {j.name!r} joins the {bone} to {j.parent.body!r}; the statics "
                                 f"express a {bone} joined to the {' or the '.join(allowed)}")
        coords = tuple(c.name for c in j.coordinates if c.name in inputs)
        if j.type == "WeldJoint" or not coords:
            raise ModelFileError(f"{osim.path}: joint {j.name!r} welds the {bone} to the {parent}; the statics need "
                                 "it to move (a welded bone is part of its parent's segment)")
        name = names[bone] or ("ac" if parent == "clavicle" else "st")
        roles[bone] = (j, parent, coords, name)
    out = {}
    idx = {c: i for i, c in enumerate(inputs)}
    for bone, (j, parent, coords, name) in roles.items():
        Rc, pc = poses[bodies[bone]]
        X = pc + ca.mtimes(Rc, ca.DM(np.reshape(j.child.translation, (3, 1))))
        cols = []
        for c in coords:
            qi = q[idx[c]]
            dR = ca.jacobian(ca.vec(Rc), qi)
            w = _vee(ca.mtimes(ca.reshape(dR, 3, 3), Rc.T))
            cols.append(ca.vertcat(ca.jacobian(X, qi), w))
        J = ca.horzcat(*cols)  # twists (v at X; omega) per unit coordinate rate, ground
        out[bone] = dict(joint=j, parent=parent, coords=coords, name=name, centre=X, J=J)
    return out


def _classify(osim, roles, fJ, q0):
    """Reaction kind and unknowns of each joint from its twists at the default posture."""
    for bone, r in roles.items():
        J = np.array(fJ[bone](q0))
        v, w = J[:3], J[3:]
        dof = J.shape[1]
        rotational = np.abs(v).max() < 1e-10
        rank = np.linalg.matrix_rank(J, tol=1e-9)
        if rank < dof:
            raise ModelFileError(f"{osim.path}: joint {r['joint'].name!r}: its {dof} coordinates move the {bone} in "
                                 f"only {rank} independent ways at the default posture")
        name = r["name"]
        if rotational and dof == 3:
            kind, unknowns = "ball", tuple(f"{name}.{a}" for a in "xyz")
        elif rotational:
            kind, unknowns = "constraint", tuple(f"{name}.{a}" for a in "xyz") + tuple(
                f"{name}.moment{i + 1}" for i in range(3 - dof))
        else:
            kind, unknowns = "constraint", tuple(f"{name}.{i + 1}" for i in range(6 - dof))
        r.update(kind=kind, unknowns=unknowns, rotational=bool(rotational))
        # a basis that follows the posture: project fixed candidate wrenches (the unit force
        # and moment axes most in the null space at the default posture)
        if kind == "constraint" and not rotational:
            P = np.eye(6) - J @ np.linalg.pinv(J)
            order = np.argsort(-np.linalg.norm(P, axis=0), kind="stable")
            pick = []
            for c in order:
                trial = P[:, pick + [int(c)]]
                if np.linalg.matrix_rank(trial, tol=1e-6) == len(pick) + 1:
                    pick.append(int(c))
                if len(pick) == 6 - dof:
                    break
            r["candidates"] = tuple(pick)
        elif kind == "constraint":
            P = np.eye(3) - w @ np.linalg.pinv(w)
            order = np.argsort(-np.linalg.norm(P, axis=0), kind="stable")
            r["candidates"] = tuple(int(c) for c in order[:3 - dof])


def constraint_basis(J: np.ndarray, candidates, rotational: bool) -> np.ndarray:
    """(N, 6, m) orthonormal wrenches (force; moment about the joint centre) that do no work
    on the twists ``J`` (N, 6, dof): the candidates' projections, Gram-Schmidt in order."""
    n = J.shape[0]
    if rotational:  # three forces, and the moments orthogonal to the axes
        w = J[:, 3:]
        P = np.eye(3) - w @ np.linalg.pinv(w)
        M = P[:, :, list(candidates)]
        M = _orthonormal(M)
        B = np.zeros((n, 6, 3 + M.shape[2]))
        B[:, :3, :3] = np.eye(3)
        B[:, 3:, 3:] = M
        return B
    P = np.eye(6) - J @ np.linalg.pinv(J)
    return _orthonormal(P[:, :, list(candidates)])


def _orthonormal(V: np.ndarray) -> np.ndarray:
    out = np.empty_like(V)
    for i in range(V.shape[2]):
        v = V[:, :, i].copy()
        for k in range(i):
            v -= np.einsum("ni,ni->n", v, out[:, :, k])[:, None] * out[:, :, k]
        out[:, :, i] = v / np.linalg.norm(v, axis=1, keepdims=True)
    return out


def _glenoid(osim, bodies, glenoid, gh_local):
    """Glenoid centre, normal and superior direction in the scapula frame (see the module docstring)."""
    if glenoid is not None:
        n = np.asarray(glenoid["normal"], float)
        s = np.asarray(glenoid["superior"], float)
        n /= np.linalg.norm(n)
        s = s - (s @ n) * n
        return np.asarray(glenoid.get("centre", gh_local), float), n, s / np.linalg.norm(s)
    from .convert import DELFT_CM, _frame_from_scapula_landmarks

    mk = {m.lower(): mm for m, mm in osim.markers.items() if mm.body == bodies["scapula"]}
    need = [k for k in ("aa", "ts", "ai") if k not in mk]
    if need:
        raise ModelFileError(f"{osim.path}: the model defines no glenoid and its scapula has no marker "
                             f"{', '.join(x.upper() for x in need)} to build the default one from; give "
                             "glenoid={'normal': ..., 'superior': ...} (scapula frame)")
    m = {k.upper(): np.array(mk[k].location, float) for k in ("aa", "ts", "ai")}
    D = {k: np.array(v) / 100.0 for k, v in DELFT_CM.items()}
    RL = _frame_from_scapula_landmarks(D["AA"], D["TS"], D["AI"])
    into = RL.T @ (D["GC"] - D["GH"])
    into /= np.linalg.norm(into)
    RB = _frame_from_scapula_landmarks(m["AA"], m["TS"], m["AI"])
    into_b = RB @ into
    if into_b @ ((m["AA"] + m["TS"] + m["AI"]) / 3 - gh_local) <= 0:
        raise ModelFileError(f"{osim.path}: the glenoid direction from the AA, TS and AI markers does not point "
                             "from the humeral head towards the scapula; give glenoid= explicitly")
    normal = -into_b
    sup = m["AA"] - m["AI"]
    sup = sup - (sup @ normal) * normal
    return gh_local, normal, sup / np.linalg.norm(sup)


def load_osim_model(path, *, bodies: dict | None = None, glenoid: dict | None = None,
                    theta_max_deg: float = 44.37, phi_max_deg: float = 38.55,
                    cylinder_method: str = "exact") -> OsimShoulderModel:
    """Build a shoulder model from an OpenSim ``.osim`` file (see the module docstring).

    ``theta_max_deg``/``phi_max_deg``: the GH stability cone (default DAS4's).
    """
    from ..osim import read_osim
    from ..wrapping import wrap_path  # noqa: F401  (imported here so a missing module fails early)
    from .osim_kinematics import OsimKinematics

    t0 = time.perf_counter()
    path = Path(path)
    osim = read_osim(path)
    bm = _find_bodies(osim, bodies)
    inv = {v: k for k, v in bm.items()}
    joint_of = {j.child.body: j for j in osim.joints}
    for c in osim.constraints:
        if c.type != "PointConstraint":
            raise ModelFileError(f"{path}: constraint {c.name!r} ({c.type}) couples coordinates; the statics "
                                 "express point constraints between bones only")
    # inputs: the coordinates of the shoulder joints, then elbow and forearm
    def coords_of(bone):
        j = joint_of[bm[bone]]
        return tuple(c.name for c in j.coordinates if not c.locked)

    shoulder = coords_of("clavicle") + coords_of("scapula") + coords_of("humerus")
    fore = []
    for bone in ("ulna", "radius"):
        cs = coords_of(bone)
        if len(cs) != 1:
            raise ModelFileError(f"{path}: joint {joint_of[bm[bone]].name!r} of the {bone} has {len(cs)} free "
                                 "coordinates; the statics carry the forearm at one elbow and one forearm angle")
        fore += list(cs)
    # the hand's own joint (a weld in Seth 2019; wrist coordinates otherwise) is held at its defaults
    tj = joint_of.get(bm["thorax"])
    thorax_coords = tuple(c.name for c in tj.coordinates) if tj is not None else ()
    inputs = shoulder + tuple(fore)
    kin = OsimKinematics(osim, coordinates=inputs + thorax_coords)
    nq = len(inputs)
    q = ca.SX.sym("q", nq)
    qt = ca.SX.sym("qt", len(thorax_coords))
    qd = kin.default_q()[nq:]
    q_full = ca.vertcat(q, ca.DM(qd))
    P_ground = kin.poses(q_full)
    # everything in the thorax frame (the thorax held at the file's default pose)
    Rt, pt = P_ground[bm["thorax"]]
    poses = {b: (ca.mtimes(Rt.T, R), ca.mtimes(Rt.T, p - pt)) for b, (R, p) in P_ground.items()}

    roles = _joint_roles(osim, kin, bm, q, poses, inputs)
    fJ = {b: ca.Function(f"J_{b}", [q], [r["J"]]) for b, r in roles.items()}
    q0 = kin.default_q()[:nq]
    _classify(osim, roles, fJ, q0)

    # the point constraint clavicle-scapula
    ac_point = None
    for c in osim.constraints:
        d = c.data
        pair = {inv.get(d["body_1"]), inv.get(d["body_2"])}
        if pair != {"clavicle", "scapula"}:
            raise ModelFileError(f"{path}: point constraint {c.name!r} joins {d['body_1']!r} and {d['body_2']!r}; "
                                 "the statics express one between the clavicle and the scapula")
        first = inv.get(d["body_1"]) == "clavicle"
        ends = {"clavicle": (d["body_1"], d["location_body_1"]) if first else (d["body_2"], d["location_body_2"]),
                "scapula": (d["body_2"], d["location_body_2"]) if first else (d["body_1"], d["location_body_1"])}
        pts = {}
        for bone, (b, loc) in ends.items():
            R, p = poses[b]
            pts[bone] = p + ca.mtimes(R, ca.DM(np.reshape(loc, (3, 1))))
        ac_point, ac_parent = pts["scapula"], pts["clavicle"]
    if ac_point is not None and roles["scapula"]["name"] == "ac":
        raise ModelFileError(f"{path}: the scapula has both a joint with the clavicle and a point constraint")

    reactions = []
    order = ["clavicle", "scapula"]
    for bone in order:
        r = roles[bone]
        reactions.append(Reaction(r["name"], r["kind"], r["parent"], bone, r["unknowns"]))
    if ac_point is not None:
        reactions.append(Reaction("ac", "ball", "clavicle", "scapula", ("ac.x", "ac.y", "ac.z")))
    r = roles["humerus"]
    if r["kind"] != "ball":
        raise ModelFileError(f"{path}: joint {r['joint'].name!r} (GH) must be a ball joint (three rotations about "
                             "a fixed centre) for the glenoid cone; it is not")
    reactions.append(Reaction("gh", "ball", "scapula", "humerus", r["unknowns"]))
    scap_ref = "ac" if ac_point is not None else roles["scapula"]["name"]
    segs = (Segment("clavicle", ("clavicle",), "sc"), Segment("scapula", ("scapula",), scap_ref),
            Segment("humerus", ("humerus",) + CARRIED, "gh", carries_hand_load=True))
    top = check_topology(Topology(segs, tuple(reactions)), str(path))
    centres = {roles[b]["name"]: roles[b]["centre"] for b in roles}
    if ac_point is not None:
        centres["ac"] = ac_point
    refs = [centres[s.reference] for s in segs]

    # muscles. The moving path points' locations take their own copy of the coordinates,
    # qm, so that the work a tension does through a point's motion on its bone (a
    # generalized force on the coordinates that move it, not a force at the point) can be
    # told from the work it does through the bones' motion (the wrench of its segments).
    owner = {bm[b]: ("humerus" if b in CARRIED else b) for b in ROLES}
    seg_of = {"clavicle": 0, "scapula": 1, "humerus": 2}
    qm = ca.SX.sym("qm", nq)
    qm_full = ca.vertcat(qm, ca.DM(qd))
    muscles, Ls, cols = [], [], []
    for m in osim.muscles:
        for pp in m.points:
            if pp.body not in owner:
                raise ModelFileError(f"{path}: muscle {m.name!r} has a path point on body {pp.body!r}, which is not a "
                                     f"bone of the shoulder ({', '.join(owner)})")
        geom = kin.muscle_path(m, qm_full, poses=poses, cylinder_method=cylinder_method, any_wrap_method=True)
        Ls.append(geom.length)
        F = [ca.SX.zeros(3) for _ in range(3)]
        M = [ca.SX.zeros(3) for _ in range(3)]
        for a, oa, b, ob in geom.segments:
            d = b - a
            u = d / ca.sqrt(ca.dot(d, d))
            for pnt, own, sgn in ((a, oa, 1.0), (b, ob, -1.0)):
                s = seg_of.get(owner.get(own, own))
                if s is not None:
                    F[s] = F[s] + sgn * u
                    M[s] = M[s] + sgn * ca.cross(pnt - refs[s], u)
        cols.append(ca.vertcat(*[ca.vertcat(F[s], M[s]) for s in range(3)]))
        grp = m.name.rsplit("_", 1)[0] if "_" in m.name else m.name
        pcsa = m.max_isometric_force / SIGMA
        muscles.append(MuscleSpec(name=m.name, group=grp, part=m.name, source_part=m.name,
                                  points=tuple((inv.get(p.body, p.body), np.array(p.location)) for p in m.points),
                                  wraps=tuple((w.object, tuple(w.range)) for w in m.wraps),
                                  max_isometric_force=m.max_isometric_force, optimal_fiber_length=m.optimal_fiber_length,
                                  tendon_slack_length=m.tendon_slack_length, pennation_angle=m.pennation_angle,
                                  pcsa_cm2=pcsa, mass_kg=RHO * pcsa * m.optimal_fiber_length * 100 / 1000,
                                  arm_muscle=False))
    L_raw = ca.vertcat(*Ls)
    W = ca.horzcat(*cols)
    # moving points: tau (k x coordinates) = -dL/dqm, carried as a wrench pair at each
    # joint that does this work on its coordinates: w = J (J^T J)^-1 tau
    tau = -ca.jacobian(L_raw, qm)
    idx = {c: i for i, c in enumerate(inputs)}
    for bone, r in roles.items():
        ci = [idx[c] for c in r["coords"]]
        t = tau[:, ci]
        if t.nnz():
            J = r["J"]
            w = ca.mtimes(J, ca.solve(ca.mtimes(J.T, J), t.T))  # 6 x k
            X = r["centre"]
            extra = []
            for s in range(3):
                e = ca.SX.zeros(6, w.shape[1])
                for body, sgn in ((bone, 1.0), (r["parent"], -1.0)):
                    if seg_of.get(body) == s:
                        Fm = w[:3, :]
                        Mm = w[3:, :] + ca.horzcat(*[ca.cross(X - refs[s], Fm[:, j]) for j in range(w.shape[1])])
                        e = e + sgn * ca.vertcat(Fm, Mm)
                extra.append(e)
            W = W + ca.vertcat(*extra)
    L = ca.substitute(L_raw, qm, q)
    W = ca.substitute(W, qm, q)

    # masses: the bones' centres of mass, the forearm and hand lumped, the hand's
    def com(b):
        R, p = poses[bm[b]]
        return p + ca.mtimes(R, ca.DM(np.reshape(osim.bodies[bm[b]].com, (3, 1))))

    mass = {b: osim.bodies[bm[b]].mass for b in ROLES}
    mf = sum(mass[b] for b in CARRIED)
    cf = sum(mass[b] * com(b) for b in CARRIED) / mf
    coms = ca.horzcat(com("clavicle"), com("scapula"), com("humerus"), cf)
    origins = ca.horzcat(*refs)
    gh_local = np.asarray(roles["humerus"]["joint"].parent.translation, float)
    if joint_of[bm["humerus"]].parent.body != bm["scapula"]:
        raise ModelFileError(f"{path}: the GH joint's parent frame is not on the scapula")
    gc, gn, gs = _glenoid(osim, bm, glenoid, gh_local)
    Rs = poses[bm["scapula"]][0]
    z = ca.mtimes(Rs, ca.DM(gn))
    y = ca.mtimes(Rs, ca.DM(gs))
    gl = ca.horzcat(ca.cross(y, z), y, z).T  # rows x, y, z
    outs = {"L": L, "W": W, "origins": origins, "com": coms, "hand_com": com("hand"), "glenoid_axes": gl}
    for b, r in roles.items():
        outs[f"centre_{r['name']}"] = r["centre"]
        if r["kind"] == "constraint":
            outs[f"J_{r['name']}"] = r["J"]
    if ac_point is not None:
        outs["centre_ac"] = ac_point
        outs["parent_ac"] = ac_parent
    Rb = [poses[bm[b]][0] for b in ("clavicle", "scapula", "humerus")]
    f_geo = ca.Function("geometry", [q], list(outs.values()), ["q"], list(outs))
    f_or = ca.Function("orientations", [q], Rb, ["q"], ["R_clavicle", "R_scapula", "R_humerus"])
    Rt_sym = kin.poses(ca.vertcat(ca.DM(kin.default_q()[:nq]), qt))[bm["thorax"]][0] if thorax_coords else ca.DM.eye(3)
    f_th = ca.Function("thorax", [qt], [Rt_sym], ["qt"], ["R_thorax"])

    bones_spec = {}
    for b in ROLES:
        ob = osim.bodies[bm[b]]
        I6 = np.asarray(ob.inertia, float)
        I = np.array([[I6[0], I6[3], I6[4]], [I6[3], I6[1], I6[5]], [I6[4], I6[5], I6[2]]])
        bones_spec[b] = Bone(b, float(ob.mass), np.asarray(ob.com, float), I, bm[b])
    fc = osim.coordinates()
    forearm = ForearmSpec(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]),
                          fc[fore[0]].default, fc[fore[1]].default, tuple(fc[fore[0]].range), tuple(fc[fore[1]].range))
    st = joint_of[bm["scapula"]]
    radii = np.asarray(st.extra.get("thorax_ellipsoid_radii_x_y_z", (np.nan,) * 3), float) if st.extra else np.full(3, np.nan)
    spec = ModelSpec(path=str(path), name=path.stem, description=f"OpenSim model {osim.name} read by musclefit",
                     source=str(path), citation="", license="", parameter_set="osim", specific_tension=SIGMA,
                     muscle_density=RHO, gravity=np.asarray(osim.gravity, float), bones=bones_spec, joints={},
                     forearm=forearm, ellipsoid_centre=np.full(3, np.nan), ellipsoid_radii=radii, contact_points={},
                     glenoid_centre=gc, glenoid_normal=gn, glenoid_superior=gs,
                     theta_max=math.radians(theta_max_deg), phi_max=math.radians(phi_max_deg),
                     conoid_origin=np.full(3, np.nan), conoid_insertion=np.full(3, np.nan), conoid_slack=1.0,
                     reference_posture={}, landmarks={}, wraps={}, muscles=tuple(muscles), topology=top,
                     extra={"osim_roles": {b: dict(joint=r["joint"].name, name=r["name"], kind=r["kind"], coordinates=r["coords"],
                                                   candidates=r.get("candidates"), rotational=r["rotational"])
                                           for b, r in roles.items()}})
    funcs = _OsimFunctions({"geometry": f_geo, "orientations": f_or, "thorax": f_th})
    return OsimShoulderModel(spec, muscles, funcs, kin, bm, spec.extra["osim_roles"], shoulder, tuple(fore),
                             thorax_coords, time.perf_counter() - t0)


class _OsimFunctions(dict):
    """The model's CasADi functions (no compiled library)."""


def osim_reaction_data(model: OsimShoulderModel, out: dict, n: int) -> dict:
    """:func:`musclefit.statics.reaction_data` of an OpenSim model from its geometry outputs."""
    data = {"centres": {}, "contact": {}, "ligament": {}, "constraint": {}, "parent_points": {}}
    for key, v in out.items():
        if key.startswith("centre_"):
            data["centres"][key[7:]] = v
        elif key.startswith("parent_"):
            data["parent_points"][key[7:]] = v
    for bone, r in model.roles.items():
        if r["kind"] == "constraint":
            name = r["name"]
            J = out[f"J_{name}"]
            data["constraint"][name] = (data["centres"][name], constraint_basis(J, r["candidates"], r["rotational"]))
    return data
