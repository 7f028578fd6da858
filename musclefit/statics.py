"""The static-optimisation problem of a frame: 18 equilibrium equations of the shoulder.

Unknowns ``x`` (in this order, names in :attr:`Layout.names`):

- ``force.<element>``: the tension of every muscle element [N];
- ``sc.x, sc.y, sc.z``, ``ac.*``, ``gh.*``: the joint reaction forces [N], thorax frame,
  the force of the proximal bone on the distal one (SC: thorax on clavicle, AC: clavicle
  on scapula, GH: scapula on humerus);
- ``st.ts``, ``st.ai``: the scapulothoracic contact forces [N] at the TS and AI contact
  points, along the outward normal of the thorax ellipsoid at those points (compressive
  only: >= 0);
- ``conoid`` (when switched on): the conoid ligament tension [N] (tension only).

Equations (rows of ``A x = b``), thorax frame: force of the clavicle (0-2), its moment
about SC (3-5), force of the scapula (6-8), its moment about AC (9-11), force of the
humerus with forearm, hand and hand load (12-14), its moment about GH (15-17).

For each bone (lumped body for the humerus) of mass m, centre of mass c, inertia I (about
c, thorax frame), angular velocity omega and acceleration alpha, with P its proximal joint
centre and g gravity in the thorax frame:

.. math::
    \\sum F_{unknown} = m (a_c - g), \\qquad
    \\sum M_{P,unknown} = I\\alpha + \\omega \\times I\\omega + (c - P) \\times m (a_c - g).

In static mode a_c = alpha = omega = 0. The thorax frame is taken as inertial (the thorax
does not accelerate); a thorax tilted in the laboratory only turns gravity.

Glenoid frame (axes fixed in the scapula, from the model file): ``z`` the outward normal
of the glenoid (from the glenoid towards the humeral head), ``y`` superior, ``x = y x z``
(anterior for a right shoulder). A compressive GH force (scapula on humerus) has
``gh.glenoid.z > 0``; the stability ratio is

.. math:: s = \\sqrt{(F_y / (F_z \\tan\\theta_{max}))^2 + (F_x / (F_z \\tan\\phi_{max}))^2},

``s <= 1`` inside the published limits (``inf`` when F_z <= 0). The cone ``s <= 1`` is a
second-order cone in the GH unknowns.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .errors import ProblemError
from .model.hill import active_force_length, fibre_state, force_velocity, passive_force_length
from .model.topology import Reaction, Topology, das4_topology
from .spatial import axis_angle, skew  # noqa: F401  (skew: re-exported)

_DAS4 = das4_topology()
N_EQ = _DAS4.n_eq  # the equations of musclefit's own (DAS4-topology) model files; see Layout.eq_names
EQ_NAMES = _DAS4.eq_names


@dataclass(frozen=True)
class Layout:
    """Where each unknown sits in ``x``: the muscle forces first, then each reaction block of
    the model's :class:`~musclefit.model.topology.Topology` in its order (names in
    :attr:`names`, slices in :attr:`blocks`)."""

    n_muscles: int
    conoid: bool  # the optional reactions (the conoid ligament) are in
    names: tuple[str, ...]
    blocks: dict = field(default_factory=dict)  # reaction name -> slice of x
    topology: Topology = _DAS4

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def eq_names(self) -> tuple[str, ...]:
        return self.topology.eq_names

    @property
    def n_eq(self) -> int:
        return self.topology.n_eq

    @property
    def reactions(self) -> tuple[Reaction, ...]:
        return self.topology.active(self.conoid)

    def block(self, name: str) -> slice:
        try:
            return self.blocks[name]
        except KeyError:
            raise KeyError(f"the model has no reaction {name!r} in this run (it has {', '.join(self.blocks)})") from None

    @property
    def sc(self) -> slice:
        return self.block("sc")

    @property
    def ac(self) -> slice:
        return self.block("ac")

    @property
    def gh(self) -> slice:
        return self.block("gh")

    @property
    def st(self) -> slice:
        return self.block("st")

    @property
    def conoid_idx(self) -> int | None:
        return self.blocks["conoid"].start if "conoid" in self.blocks else None

    def lower_bounds(self) -> np.ndarray:
        """The lower bounds of the reaction unknowns (0 for contacts and ligaments)."""
        out = np.full(self.n - self.n_muscles, -np.inf)
        for r in self.reactions:
            sl = self.blocks[r.name]
            out[sl.start - self.n_muscles:sl.stop - self.n_muscles] = r.lower
        return out


def make_layout(model, conoid: bool = False) -> Layout:
    top = getattr(model, "topology", None) or _DAS4
    names = [f"force.{e}" for e in model.element_names]
    blocks = {}
    for r in top.active(conoid):
        blocks[r.name] = slice(len(names), len(names) + len(r.unknowns))
        names.extend(r.unknowns)
    return Layout(model.n_elements, conoid, tuple(names), blocks, top)


@dataclass(frozen=True)
class Frames:
    """The postures and loads of N frames (arrays over frames; SI units, thorax frame).

    ``R`` (N, 3, 3, 3): rotation matrices of clavicle, scapula, humerus (bone -> thorax);
    ``elbow``, ``pronation`` (N,) rad; ``hand_load`` (N,) kg; ``gravity`` (N, 3) m/s^2 in
    the thorax frame. Dynamic mode adds ``omega``, ``alpha`` (N, 3, 3) rad/s, rad/s^2 per
    bone (rows clavicle, scapula, humerus) and ``com_acc`` (N, 3, 3) m/s^2 of the three
    (lumped) centres of mass, and either ``length_rate`` (N, n) m/s of every element or
    ``origin_velocity`` (N, 3, 3) m/s of SC, AC, GH, from which :func:`assemble` computes
    the lengthening rates by virtual power.
    """

    R: np.ndarray
    elbow: np.ndarray
    pronation: np.ndarray
    hand_load: np.ndarray
    gravity: np.ndarray
    time: np.ndarray | None = None
    cutoff: dict | None = None  # dynamic mode: the low-pass cut-off used and how it was chosen
    omega: np.ndarray | None = None
    alpha: np.ndarray | None = None
    com_acc: np.ndarray | None = None
    length_rate: np.ndarray | None = None
    origin_velocity: np.ndarray | None = None
    coordinates: np.ndarray | None = None  # (N, q) the inputs of a model built from an .osim file

    @property
    def n(self) -> int:
        return self.R.shape[0]

    @property
    def dynamic(self) -> bool:
        return self.omega is not None


def frames_from_coordinates(model, q, elbow=None, pronation=None, hand_load=0.0, gravity=None) -> Frames:
    """Frames from model coordinates ``q`` (N, 9) (rad)."""
    q = np.atleast_2d(np.asarray(q, float))
    if q.shape[1] != 9:
        raise ProblemError(f"coordinates must have 9 columns ({', '.join(model.coordinate_names)}), got {q.shape[1]}")
    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))[0]
        raise ProblemError(f"coordinate {model.coordinate_names[bad[1]]} of frame {bad[0]} is not finite")
    f = model.functions["orientations"].map(q.shape[0])
    out = f(q=q.T)
    R = np.stack([_unstack3(np.array(out[k])) for k in ("R_clavicle", "R_scapula", "R_humerus")], axis=1)
    return make_frames(model, R, elbow, pronation, hand_load, gravity)


def _unstack3(M: np.ndarray) -> np.ndarray:
    """casadi map output (3, 3N) -> (N, 3, 3)."""
    return M.reshape(3, -1, 3).transpose(1, 0, 2)


def make_frames(model, R, elbow=None, pronation=None, hand_load=0.0, gravity=None, **dyn) -> Frames:
    R = np.asarray(R, float)
    if R.ndim == 3:
        R = R[None]
    n = R.shape[0]
    fa = model.spec.forearm

    def col(v, default, name):
        a = np.full(n, default, float) if v is None else np.broadcast_to(np.asarray(v, float), (n,)).copy()
        if not np.all(np.isfinite(a)):
            raise ProblemError(f"{name} is not finite in frame {int(np.argmax(~np.isfinite(a)))}")
        return a

    load = col(hand_load, 0.0, "hand load")
    if np.any(load < 0):
        raise ProblemError(f"hand load is negative ({load[load < 0][0]} kg) in frame {int(np.argmax(load < 0))}; "
                           "a load is a mass held in the hand, >= 0 kg")
    g = np.broadcast_to(model.spec.gravity if gravity is None else np.asarray(gravity, float), (n, 3)).copy()
    if not np.all(np.isfinite(R)):
        bad = int(np.argmax(~np.isfinite(R).reshape(n, -1).all(axis=1)))
        raise ProblemError(f"bone orientation is not finite in frame {bad}; give finite angles")
    return Frames(R, col(elbow, fa.default_elbow_flexion, "elbow flexion"),
                  col(pronation, fa.default_pronation, "forearm pronation"), load, g, **dyn)


@dataclass(frozen=True)
class Assembled:
    """The numbers of N frames' problems, in batch (see :func:`assemble`)."""

    layout: Layout
    A: np.ndarray  # (N, 18, n)
    b: np.ndarray  # (N, 18)
    lb: np.ndarray  # (N, n)
    ub: np.ndarray  # (N, n)
    scale: np.ndarray  # (N, k) active range F0 cos(a) fl fv
    passive: np.ndarray  # (N, k)
    cone: np.ndarray  # (N, 3, 3): rows z, y / tan(theta), x / tan(phi) of the glenoid, thorax frame
    glenoid_axes: np.ndarray  # (N, 3, 3): rows x, y, z of the glenoid frame in the thorax frame
    lengths: np.ndarray  # (N, k)
    fibre_length: np.ndarray  # (N, k) normalised
    geometry: dict = field(repr=False, default_factory=dict)
    timings: dict = field(default_factory=dict)


def _mapped_geometry(model, n: int):
    """The geometry function mapped over n frames (compiled when available); building a map
    costs about 0.1 ms per frame, so the model's evaluator keeps them per size."""
    from .model.evaluator import evaluator_of

    ev = evaluator_of(model)
    f = ev.fast or model.functions["geometry"]

    def build():
        # without the drawing points, which are as many numbers as W and unused here
        ins = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
        outs = f(*ins)
        g = ca.Function("geometry_solve", ins, list(outs[:4]), [f.name_in(i) for i in range(f.n_in())],
                        ["L", "W", "origins", "com"])
        return g.map(n, "serial")

    return ev.cached(("geometry", n, id(f)), build)


def evaluate_geometry(model, frames: Frames) -> dict[str, np.ndarray]:
    """Evaluate the model's ``geometry`` function for all frames at once (CasADi map)."""
    n = frames.n
    if frames.coordinates is not None and hasattr(model, "input_names"):
        return _osim_geometry(model, frames)
    from .model.evaluator import evaluator_of

    native = evaluator_of(model).native
    if native is not None:
        return native(frames.R, frames.elbow, frames.pronation)
    fm = _mapped_geometry(model, n)
    R = frames.R
    args = dict(R_clavicle=R[:, 0].transpose(1, 0, 2).reshape(3, 3 * n),
                R_scapula=R[:, 1].transpose(1, 0, 2).reshape(3, 3 * n),
                R_humerus=R[:, 2].transpose(1, 0, 2).reshape(3, 3 * n),
                elbow=frames.elbow[None, :], pronation=frames.pronation[None, :])
    out = fm(**args)
    k = model.n_elements
    # DM.full() hands over the numbers as one array (np.array(DM) goes element by element)
    L = out["L"].full().reshape(k, n).T
    W = out["W"].full().reshape(out["W"].size1(), n, k).transpose(1, 0, 2)
    origins = out["origins"].full().reshape(3, n, 3).transpose(1, 2, 0)  # (N, joint, xyz)
    com = out["com"].full().reshape(3, n, 4).transpose(1, 2, 0)  # (N, body, xyz)
    return {"L": L, "W": W, "origins": origins, "com": com}


def _osim_geometry(model, frames: Frames) -> dict[str, np.ndarray]:
    """The geometry of a model built from an .osim file (:mod:`musclefit.model.osim_shoulder`),
    with the per-frame reaction data, glenoid axes and hand centre of mass it emits."""
    from .model.osim_shoulder import osim_reaction_data

    from .model.evaluator import evaluator_of

    n = frames.n
    f = model.functions["geometry"]
    fm = evaluator_of(model).cached(("geometry", n), lambda: f.map(n, "serial"))
    res = fm(q=frames.coordinates.T)
    k = model.n_elements
    out = {}
    for name in f.name_out():
        M = res[name].full()
        r, c = f.size_out(name)
        out[name] = M.reshape(r, n, c).transpose(1, 0, 2)  # (N, rows, cols)
    geo = {"L": out.pop("L")[:, :, 0].reshape(n, k), "W": out.pop("W"),
           "origins": np.swapaxes(out.pop("origins"), 1, 2), "com": np.swapaxes(out.pop("com"), 1, 2),
           "hand_com": out.pop("hand_com")[:, :, 0], "glenoid_axes": out.pop("glenoid_axes")}
    flat = {key_: (v[:, :, 0] if key_.startswith(("centre_", "parent_")) else v) for key_, v in out.items()}
    geo["reactions"] = osim_reaction_data(model, flat, n)
    return geo


def frame_data(model, frames: Frames) -> dict[str, np.ndarray]:
    """The model's per-frame quantities for N frames: its ``frame_data`` function
    (:func:`musclefit.model.shoulder.build_frame_data`) mapped over the frames, each output
    an (N, rows, cols) array (evaluated by the compiled library when it has the function)."""
    from .model.evaluator import evaluator_of

    n = frames.n
    f = model.functions["frame_data"]
    ev = evaluator_of(model)
    native = ev.native.frame_data if ev.native is not None else None
    if native is not None and ev.cached(("frame_data", "native"), lambda: _same_outputs(native, f)):
        return ev.native.frame_data_of(frames.R, frames.elbow, frames.pronation)
    fm = ev.cached(("frame_data", n), lambda: f.map(n, "serial"))
    R = frames.R
    out = fm(R_clavicle=R[:, 0].transpose(1, 0, 2).reshape(3, 3 * n),
             R_scapula=R[:, 1].transpose(1, 0, 2).reshape(3, 3 * n),
             R_humerus=R[:, 2].transpose(1, 0, 2).reshape(3, 3 * n),
             elbow=frames.elbow[None, :], pronation=frames.pronation[None, :])
    res = {}
    for name in f.name_out():
        r, c = f.size_out(name)
        res[name] = out[name].full().reshape(r, n, c).transpose(1, 0, 2)
    return res


def _same_outputs(native, f) -> bool:
    """Whether the compiled ``frame_data`` has the outputs of the model's own (names and
    shapes), so that it can stand in for it."""
    return (native.names_out == list(f.name_out())
            and [(r, c) for r, c, _ in native.shapes_out] == [f.size_out(i) for i in range(f.n_out())])


def _frame(model, frames: Frames, geo: dict | None) -> dict:
    """``geo``'s frame data (computed once per batch), else the frames' own."""
    if geo is not None and "frame" in geo:
        return geo["frame"]
    fd = frame_data(model, frames)
    if geo is not None:
        geo["frame"] = fd
    return fd


def body_points(model, frames: Frames) -> tuple[np.ndarray, np.ndarray]:
    """Joint centres (N, 3, 3: SC, AC, GH) and centres of mass (N, 4, 3: clavicle, scapula,
    humerus, forearm+hand), from the model's ``frame_data``, without the geometry function."""
    fd = frame_data(model, frames)
    return np.swapaxes(fd["centres"], 1, 2), np.swapaxes(fd["com"], 1, 2)


def _inertia_world(R, I_body):
    return R @ I_body @ np.swapaxes(R, -1, -2)


def body_loads(model, frames: Frames, geo: dict) -> np.ndarray:
    """Right-hand side b (N, 18): m (a_c - g) and the moments about each joint centre."""
    sp = model.spec
    n = frames.n
    g = frames.gravity
    b = np.zeros((n, 6 * len(MOVING_NAMES)))
    origins = geo["origins"]
    com = geo["com"]
    # lumped humerus: humerus + forearm/hand + hand load at the hand centre of mass
    m_h = sp.bones["humerus"].mass
    m_f = sum(sp.bones[x].mass for x in ("ulna", "radius", "hand"))
    # hand com position: approximate the load point by the lumped hand's com
    hand_com = geo["hand_com"] if "hand_com" in geo else _hand_com(model, frames, geo)
    masses = [np.full(n, sp.bones["clavicle"].mass), np.full(n, sp.bones["scapula"].mass),
              m_h + m_f + frames.hand_load]
    c_h = (m_h * com[:, 2] + m_f * com[:, 3] + frames.hand_load[:, None] * hand_com) / masses[2][:, None]
    coms = [com[:, 0], com[:, 1], c_h]
    for k in range(3):
        acc = np.zeros((n, 3)) if frames.com_acc is None else frames.com_acc[:, k]
        F = masses[k][:, None] * (acc - g)
        M = np.cross(coms[k] - origins[:, k], F)
        if frames.dynamic:
            R = frames.R[:, k]
            if k < 2:
                I = (_frame(model, frames, geo)[f"I_{MOVING_NAMES[k]}"] if "reactions" not in geo
                     else _inertia_world(R, model.spec.bones[MOVING_NAMES[k]].inertia))
            else:
                I = _humerus_group_inertia(model, frames, geo, c_h, hand_com)
            w = frames.omega[:, k]
            a = frames.alpha[:, k]
            M = M + np.einsum("nij,nj->ni", I, a) + np.cross(w, np.einsum("nij,nj->ni", I, w))
        b[:, 6 * k:6 * k + 3] = F
        b[:, 6 * k + 3:6 * k + 6] = M
    return b


MOVING_NAMES = ("clavicle", "scapula", "humerus")


def _hand_com(model, frames: Frames, geo: dict) -> np.ndarray:
    """(N, 3) the hand's centre of mass, where the hand load acts."""
    if "hand_com" in geo:
        return geo["hand_com"]
    return _frame(model, frames, geo)["hand_com"][:, :, 0]


def _humerus_group_inertia(model, frames, geo, c_h, hand_com):
    """(N, 3, 3) inertia of humerus, forearm, hand and hand load about their centre of mass
    ``c_h``: the model's ``I_arm`` (about the arm's own centre of mass) moved by the
    parallel-axis rule, plus the load as a point mass at ``hand_com``."""
    sp = model.spec
    fd = _frame(model, frames, geo)
    arm = ("humerus", "ulna", "radius", "hand")
    m0 = sum(sp.bones[b].mass for b in arm)
    com = np.swapaxes(fd["com"], 1, 2)
    m_f = sum(sp.bones[b].mass for b in arm[1:])
    c0 = (sp.bones["humerus"].mass * com[:, 2] + m_f * com[:, 3]) / m0
    eye = np.eye(3)

    def shift(m, d):
        return m[..., None, None] * (np.einsum("ni,ni->n", d, d)[:, None, None] * eye - np.einsum("ni,nj->nij", d, d))

    return fd["I_arm"] + shift(np.full(frames.n, m0), c0 - c_h) + shift(frames.hand_load, hand_com - c_h)


def reaction_data(model, frames: Frames, geo: dict, layout: Layout) -> dict:
    """The per-frame geometry of the reactions of ``layout`` (thorax frame, (N, 3) arrays):
    ``centres[name]`` the centre of every ball joint; ``contact[name]`` = (points (N, m, 3),
    outward normals (N, m, 3)); ``ligament[name]`` = (origin on the parent, insertion on
    the child); ``constraint[name]`` = (centre, wrench basis (N, 6, m): force, then moment
    about the centre, of the parent on the child); optionally ``parent_points[name]``, where
    a ball reaction acts on the parent when that is not the centre (a point constraint).

    A model whose geometry function emits these (``geo["reactions"]``) is taken as it is;
    for a musclefit model file (DAS4 topology) they follow from the joint centres of the
    geometry function and the bone rotations.
    """
    if "reactions" in geo:
        return geo["reactions"]
    fd = _frame(model, frames, geo)
    o = geo["origins"]  # SC, AC, GH
    out = {"centres": {"sc": o[:, 0], "ac": o[:, 1], "gh": o[:, 2]}, "contact": {}, "ligament": {}, "constraint": {}}
    order = [k.lower() for k in model.spec.contact_points]
    for r in layout.reactions:
        if r.kind == "contact":
            j = [order.index(u.split(".", 1)[1]) for u in r.unknowns]
            out["contact"][r.name] = (np.swapaxes(fd["contact_points"][:, :, j], 1, 2),
                                      np.swapaxes(fd["contact_normals"][:, :, j], 1, 2))
        elif r.kind == "ligament":
            out["ligament"][r.name] = (fd["conoid"][:, :, 0], fd["conoid"][:, :, 1])
    return out


def reaction_matrix(layout: Layout, data: dict, n: int) -> np.ndarray:
    """The columns of the equilibrium matrix of the reaction unknowns (N, n_eq, n_reactions):
    each unknown at unit value is a wrench on its child segment and the opposite wrench on
    its parent (none on the fixed thorax), with moments about each segment's reference
    point (the centre of its ``reference`` joint)."""
    top = layout.topology
    k = layout.n_muscles
    Ar = np.zeros((n, top.n_eq, layout.n - k))
    refs = [data["centres"][s.reference] for s in top.segments]
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))

    def put(cols, body, X, F, M=None, sign=1.0):
        """Unit wrenches F (N, 3, m) (and moments M about X) on ``body``, in columns ``cols``."""
        s = top.segment_index(body)
        if s is None:
            return
        Ar[:, 6 * s:6 * s + 3, cols] = Ar[:, 6 * s:6 * s + 3, cols] + sign * F
        mom = np.cross(X - refs[s][:, None, :] if X.ndim == 3 else (X - refs[s])[:, None, :],
                       np.swapaxes(F, 1, 2), axis=-1)
        mom = np.swapaxes(mom, 1, 2)
        if M is not None:
            mom = mom + M
        Ar[:, 6 * s + 3:6 * s + 6, cols] = Ar[:, 6 * s + 3:6 * s + 6, cols] + sign * mom

    for r in layout.reactions:
        sl = layout.blocks[r.name]
        cols = slice(sl.start - k, sl.stop - k)
        if r.kind == "ball":
            X = data["centres"][r.name]
            put(cols, r.child, X, eye)
            # a point constraint acts on each bone at its own point (they differ by the
            # constraint's residual in the recorded posture)
            put(cols, r.parent, data.get("parent_points", {}).get(r.name, X), eye, sign=-1.0)
        elif r.kind == "contact":
            pts, nrm = data["contact"][r.name]
            F = np.swapaxes(nrm, 1, 2)  # (N, 3, m)
            put(cols, r.child, pts, F)
            put(cols, r.parent, pts, F, sign=-1.0)
        elif r.kind == "ligament":
            po, pi = data["ligament"][r.name]
            u = (pi - po) / np.linalg.norm(pi - po, axis=1, keepdims=True)
            put(cols, r.parent, po, u[:, :, None])
            put(cols, r.child, pi, u[:, :, None], sign=-1.0)
        else:  # constraint: a wrench basis about the joint centre
            X, basis = data["constraint"][r.name]
            put(cols, r.child, X, basis[:, :3], basis[:, 3:])
            put(cols, r.parent, X, basis[:, :3], basis[:, 3:], sign=-1.0)
    return Ar


def assemble(model, frames: Frames, conoid: bool = False, layout: Layout | None = None,
             passive: bool = False) -> Assembled:
    """Build the equilibrium matrices, bounds and GH cone of N frames at once.

    Tension bounds (Hill-type, rigid tendon, De Groote et al. 2016 curves, see
    :mod:`musclefit.model.hill`): ``[F0 cos(a) fp, F0 cos(a) (fl fv + fp)]`` with
    ``passive=True``; ``[0, F0 cos(a) fl fv]`` with ``passive=False`` (the default: with the
    seed-001 parameter set some elements' fibres are far shorter than their excursion, and
    their rigid-tendon passive force grows to tens of kN on recorded motion; see the README).
    """
    import time

    t0 = time.perf_counter()
    layout = layout or make_layout(model, conoid)
    geo = evaluate_geometry(model, frames)
    t1 = time.perf_counter()
    n, k = frames.n, model.n_elements
    A = np.zeros((n, layout.n_eq, layout.n))
    A[:, :, :k] = geo["W"]
    data = reaction_data(model, frames, geo, layout)
    A[:, :, k:] = reaction_matrix(layout, data, n)
    b = body_loads(model, frames, geo)

    # Hill-type bounds (rigid tendon)
    L = geo["L"]
    F0, LoM, LsT, pen = model.F0, model.LoM, model.LsT, model.pennation
    if frames.length_rate is not None:
        vdot = frames.length_rate
    elif frames.origin_velocity is not None and frames.omega is not None:
        # dL/dt = -sum_b (F_b . v_b + M_b . omega_b), unit-tension wrench W of each element
        W = geo["W"]
        vdot = np.zeros_like(L)
        for bb in range(len(layout.topology.segments)):
            vdot -= np.einsum("ni,nik->nk", frames.origin_velocity[:, bb], W[:, 6 * bb:6 * bb + 3]) + \
                np.einsum("ni,nik->nk", frames.omega[:, bb], W[:, 6 * bb + 3:6 * bb + 6])
    else:
        vdot = np.zeros_like(L)
    lt, vt, cos_a = fibre_state(L, vdot, LoM, LsT, pen)
    fl = active_force_length(lt)
    fv = force_velocity(vt) if frames.dynamic else 1.0
    passive = np.maximum(F0 * cos_a * passive_force_length(lt), 0.0) if passive else np.zeros_like(L)
    active = np.maximum(F0 * cos_a * fl * fv, 0.0)
    # An element whose fibre is so far from its optimal length that it can develop less
    # than 0.1 % of F0 cannot act: its tension is fixed at the passive force, and its
    # activation scale set to F0 (activation 0) so that a near-zero denominator does not
    # wreck the conditioning of the criterion.
    weak = active < 1e-3 * F0
    ub_m = np.where(weak, passive, passive + active)
    active = np.where(weak, F0, active)
    lb = np.full((n, layout.n), -np.inf)
    ub = np.full((n, layout.n), np.inf)
    lb[:, :k] = passive
    ub[:, :k] = ub_m
    lb[:, k:] = layout.lower_bounds()
    # glenoid frame and cone rows
    sp = model.spec
    axes = geo["glenoid_axes"] if "glenoid_axes" in geo else _frame(model, frames, geo)["glenoid_axes"]
    x, y, z = axes[:, 0], axes[:, 1], axes[:, 2]
    cone = np.stack([z, y / math.tan(sp.theta_max), x / math.tan(sp.phi_max)], axis=1)
    t2 = time.perf_counter()
    return Assembled(layout, A, b, lb, ub, active, passive, cone, axes, L, lt, geo,
                     {"geometry": t1 - t0, "assembly": t2 - t1})


def problem_of(asm: Assembled, i: int, pcsa_m2: np.ndarray, gh_cone: bool = True, weights=None):
    """The :class:`musclefit.optim.Problem` of frame ``i`` of an :class:`Assembled` batch."""
    from .optim import Problem

    lay = asm.layout
    k = lay.n_muscles
    cones = ()
    if gh_cone:
        C = np.zeros((3, lay.n))
        C[:, lay.gh] = asm.cone[i]
        cones = (C,)
    return Problem(A_eq=asm.A[i], b_eq=asm.b[i], lb=asm.lb[i], ub=asm.ub[i], muscle_idx=np.arange(k),
                   scale=asm.scale[i], passive=asm.passive[i], pcsa=pcsa_m2, weights=weights, names=lay.names,
                   eq_names=lay.eq_names, cones=cones)


def gh_report(asm: Assembled, i: int, x: np.ndarray) -> dict:
    """GH force in the thorax and glenoid frames, magnitude and stability ratio."""
    sp_gh = x[asm.layout.gh]
    g = asm.glenoid_axes[i] @ sp_gh
    fz = g[2]
    model_tan = asm.cone[i]
    if fz > 0:
        s = math.hypot((model_tan[1] @ sp_gh) / fz, (model_tan[2] @ sp_gh) / fz)
    else:
        s = math.inf
    return {"gh": sp_gh, "gh_glenoid": g, "gh_magnitude": float(np.linalg.norm(sp_gh)), "gh_stability": s}
