"""The mechanical topology of a shoulder model, as data: what the equilibrium equations
and their unknowns are made of.

A :class:`Topology` lists

- the **segments**: the moving rigid bodies whose equilibrium is written (six equations
  each: force, then moment about the segment's *reference point*), each with the bones it
  carries rigidly (the humerus segment carries the forearm and hand at the frame's elbow
  and pronation angles, and the hand load);
- the **reactions**: every force that is not a muscle's, each a named block of unknowns:

  ``ball``
      a joint (or a point constraint) transmitting a force of any direction through one
      point and no moment: three unknowns ``<name>.x/y/z`` (thorax frame), the force of
      the parent on the child;
  ``constraint``
      a joint that also transmits moments (or forces along some directions only): the
      unknowns are the components of its constraint wrench in a basis the model gives per
      frame (the wrenches that do no work on any motion the joint allows);
  ``contact``
      compressive forces along the outward normal of a surface (the thorax ellipsoid) at
      points of the child (``>= 0``), one unknown per point;
  ``ligament``
      a tension along the line between a point of one bone and a point of another
      (``>= 0``); ``optional`` ligaments are switched on per run.

The equation names (``<segment>.<force|moment>.<x|y|z>``), the unknowns' names and the
results columns are derived from it (:func:`musclefit.statics.make_layout`).

The DAS4 topology (:func:`das4_topology`) is the one of musclefit's own model files:
SC, AC and GH ball joints, the TS and AI contact points on the thorax ellipsoid and the
conoid ligament (optional), 18 equations. A model file that names other bones or joints is
refused by :func:`check_topology` with the joint or constraint it cannot express.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import ModelFileError

KINDS = ("ball", "constraint", "contact", "ligament")
FIXED = "thorax"  # the reference body: its equilibrium is not written


@dataclass(frozen=True)
class Segment:
    """A moving rigid body of the equilibrium equations."""

    name: str
    bodies: tuple[str, ...]  # the bones it carries rigidly, its own first
    reference: str  # the reaction (joint) whose centre is the moment reference point
    carries_hand_load: bool = False


@dataclass(frozen=True)
class Reaction:
    """A block of reaction unknowns (see the module docstring for the kinds)."""

    name: str
    kind: str
    parent: str  # body (segment name, or the fixed thorax)
    child: str
    unknowns: tuple[str, ...]
    optional: bool = False

    @property
    def lower(self) -> float:
        """The lower bound of each unknown: 0 for contacts and ligaments, else free."""
        return 0.0 if self.kind in ("contact", "ligament") else -float("inf")


@dataclass(frozen=True)
class Topology:
    segments: tuple[Segment, ...]
    reactions: tuple[Reaction, ...]

    @property
    def n_eq(self) -> int:
        return 6 * len(self.segments)

    @property
    def eq_names(self) -> tuple[str, ...]:
        return tuple(f"{s.name}.{k}.{a}" for s in self.segments for k in ("force", "moment") for a in "xyz")

    @property
    def segment_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.segments)

    def segment_index(self, body: str) -> int | None:
        """The segment that carries ``body`` (None for the fixed thorax)."""
        for i, s in enumerate(self.segments):
            if body in s.bodies:
                return i
        if body == FIXED:
            return None
        raise KeyError(body)

    def reaction(self, name: str) -> Reaction:
        for r in self.reactions:
            if r.name == name:
                return r
        raise KeyError(f"the model has no reaction {name!r} (it has {', '.join(r.name for r in self.reactions)})")

    def active(self, optional: bool) -> tuple[Reaction, ...]:
        """The reactions of a run: the optional ones only with ``optional``."""
        return tuple(r for r in self.reactions if optional or not r.optional)

    @property
    def force_rows(self) -> tuple[int, ...]:
        return tuple(6 * s + a for s in range(len(self.segments)) for a in range(3))

    @property
    def moment_rows(self) -> tuple[int, ...]:
        return tuple(6 * s + 3 + a for s in range(len(self.segments)) for a in range(3))


def das4_topology(contact_points=("TS", "AI")) -> Topology:
    """The topology of a musclefit model file (format 1): thorax, clavicle, scapula and
    humerus (carrying ulna, radius and hand); SC, AC, GH ball joints; contact points on the
    thorax ellipsoid; the conoid ligament (optional)."""
    segs = (Segment("clavicle", ("clavicle",), "sc"), Segment("scapula", ("scapula",), "ac"),
            Segment("humerus", ("humerus", "ulna", "radius", "hand"), "gh", carries_hand_load=True))
    reacts = (Reaction("sc", "ball", "thorax", "clavicle", tuple(f"sc.{a}" for a in "xyz")),
              Reaction("ac", "ball", "clavicle", "scapula", tuple(f"ac.{a}" for a in "xyz")),
              Reaction("gh", "ball", "scapula", "humerus", tuple(f"gh.{a}" for a in "xyz")),
              Reaction("st", "contact", "thorax", "scapula", tuple(f"st.{p.lower()}" for p in contact_points)),
              Reaction("conoid", "ligament", "clavicle", "scapula", ("conoid",), optional=True))
    return check_topology(Topology(segs, reacts), "the DAS4 topology")


def check_topology(top: Topology, where: str) -> Topology:
    """Refuse a topology the statics cannot express, naming the reaction or segment."""
    names = set()
    bodies = {FIXED}
    for s in top.segments:
        if s.name in names:
            raise ModelFileError(f"{where}: segment {s.name!r} is defined twice")
        names.add(s.name)
        for b in s.bodies:
            if b in bodies:
                raise ModelFileError(f"{where}: bone {b!r} belongs to two segments")
            bodies.add(b)
    seen = set()
    refs = {s.reference for s in top.segments}
    for r in top.reactions:
        if r.kind not in KINDS:
            raise ModelFileError(f"{where}: reaction {r.name!r} has kind {r.kind!r}; the statics express "
                                 f"{', '.join(KINDS)}")
        if r.name in seen:
            raise ModelFileError(f"{where}: reaction {r.name!r} is defined twice")
        seen.add(r.name)
        for b in (r.parent, r.child):
            if b not in bodies:
                raise ModelFileError(f"{where}: reaction {r.name!r} acts on {b!r}, which is not a bone of the "
                                     f"model ({', '.join(sorted(bodies))})")
        if r.parent == r.child:
            raise ModelFileError(f"{where}: reaction {r.name!r} joins {r.parent!r} to itself")
        if not r.unknowns:
            raise ModelFileError(f"{where}: reaction {r.name!r} has no unknowns")
        if r.kind == "ball" and len(r.unknowns) != 3:
            raise ModelFileError(f"{where}: ball joint {r.name!r} needs 3 unknowns, got {len(r.unknowns)}")
    missing = refs - seen
    if missing:
        raise ModelFileError(f"{where}: the moment reference of a segment is the centre of reaction "
                             f"{sorted(missing)[0]!r}, which the model does not define")
    n_unknown = sum(len(r.unknowns) for r in top.reactions if not r.optional)
    if n_unknown >= top.n_eq:
        raise ModelFileError(f"{where}: {n_unknown} reaction unknowns for {top.n_eq} equations leave nothing "
                             "for the muscles to balance; a joint constrains more than it should")
    return top
