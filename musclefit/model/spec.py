"""musclefit's own model file: a TOML text file, diffable, units in every key, rounded.

Format ``musclefit-model/1``. Top-level tables (every length in metres, mass in kg, angle
in radians unless the key says ``_deg``, force in N):

``[model]``
    ``format``, ``name``, ``description``, ``source``, ``citation``, ``license``,
    ``parameter_set`` (``"barrientos2005"``: F0 = PCSA * specific tension, LoM =
    mass / (PCSA * 1.0576 g/cm^3), LsT = LMT(reference posture) - LoM, pennation 0; or
    ``"osim"``: the source file's own values), ``specific_tension_N_per_cm2``,
    ``muscle_density_g_per_cm3``, ``gravity_m_per_s2`` (vector, thorax frame).
``[bones.<name>]``
    ``mass_kg``, ``com_m``, ``inertia_kg_m2`` (Ixx Iyy Izz Ixy Ixz Iyz about the centre of
    mass, bone frame), ``osim_body``.
``[joints.<SC|AC|GH>]``
    ``parent``, ``child``, ``location_in_parent_m`` (joint centre = child bone origin),
    ``coordinates``, ``axes`` (rotation axes applied in order, each about the already
    rotated axes: R = R(a1, q1) R(a2, q2) R(a3, q3)), ``default_rad``, ``range_rad``.
``[forearm]``
    elbow and forearm joints carried by the humerus and the mass properties of ulna, radius
    and the lumped hand; ``default_elbow_flexion_rad``, ``default_pronation_rad``.
``[thorax_ellipsoid]``, ``[contact]`` (TS and AI contact points in the scapula frame),
``[glenoid]``, ``[conoid]``, ``[reference_posture]``, ``[landmarks.<name>]`` (bony landmarks:
they define the ISB frames), ``[markers.<name>]`` (optional: the subject's markers placed on
a static trial, ``bone`` and ``position_m`` as a landmark's, and ``placed_on``; inverse
kinematics fits them in place of the landmarks of the same name; :mod:`musclefit.ik`),
``[[wrap]]``, ``[[muscle]]``.

:func:`load_spec` validates everything on load and raises one :class:`ModelFileError`
naming the file and the element.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ModelFileError
from ..tracked import Tracked, unasked
from .topology import Topology, das4_topology

FORMAT = "musclefit-model/1"
BONES = ("thorax", "clavicle", "scapula", "humerus")
FOREARM_BONES = ("ulna", "radius", "hand")
ALL_BONES = BONES + FOREARM_BONES
JOINTS = ("SC", "AC", "GH")
WRAP_TYPES = ("sphere", "cylinder", "ellipsoid")
QUADRANTS = ("all", "x", "-x", "y", "-y", "z", "-z")
PARAMETER_SETS = ("das4_calibrated", "barrientos2005", "osim")
#: Names a ``[markers.<name>]`` table may have: the landmarks inverse kinematics fits
#: (:data:`musclefit.ik.FITTED_LANDMARKS`).
MARKER_NAMES = ("SC", "AC", "AA", "TS", "AI", "GH", "EL", "EM", "ELEM")


@dataclass(frozen=True)
class Bone:
    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # 3x3 about the com, bone frame
    osim_body: str = ""


@dataclass(frozen=True)
class JointSpec:
    name: str
    parent: str
    child: str
    location: np.ndarray
    coordinates: tuple[str, ...]
    axes: np.ndarray  # (k, 3)
    default: np.ndarray
    range: np.ndarray  # (k, 2)


@dataclass(frozen=True)
class ForearmSpec:
    elbow_location: np.ndarray  # in humerus frame
    elbow_axis: np.ndarray
    pronation_location: np.ndarray  # in ulna frame
    pronation_axis: np.ndarray
    default_elbow_flexion: float
    default_pronation: float
    elbow_range: tuple[float, float]
    pronation_range: tuple[float, float]


@dataclass(frozen=True)
class WrapSpec:
    name: str
    type: str
    bone: str
    translation: np.ndarray
    rotation: np.ndarray  # body-fixed XYZ angles
    quadrant: str
    radius: float | None = None
    length: float | None = None
    dimensions: np.ndarray | None = None


@dataclass(frozen=True)
class MuscleSpec:
    name: str
    group: str
    part: str
    points: tuple[tuple[str, np.ndarray], ...]
    wraps: tuple[tuple[str, tuple[int, int]], ...]
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_angle: float
    pcsa_cm2: float
    mass_kg: float
    arm_muscle: bool = False  # biceps and triceps long head (switchable)
    source_part: str = ""  # the part's name in the parameter source (seed 001's Spanish names; DAS4's group)

    @property
    def bones(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(b for b, _ in self.points))


@dataclass(frozen=True)
class ModelSpec:
    """Everything a musclefit model file holds. Immutable."""

    def __repr__(self) -> str:
        return (f"<ModelSpec {self.name!r} from {self.path}: {len(self.muscles)} muscle elements, bones "
                f"{', '.join(self.bones)}, joints {', '.join(self.joints)}, parameter set {self.parameter_set}>")

    path: str
    name: str
    description: str
    source: str
    citation: str
    license: str
    parameter_set: str
    specific_tension: float  # N/cm^2
    muscle_density: float  # g/cm^3
    gravity: np.ndarray
    bones: dict[str, Bone]
    joints: dict[str, JointSpec]
    forearm: ForearmSpec
    ellipsoid_centre: np.ndarray
    ellipsoid_radii: np.ndarray
    contact_points: dict[str, np.ndarray]  # TS, AI in scapula frame
    glenoid_centre: np.ndarray  # scapula frame
    glenoid_normal: np.ndarray  # unit, scapula frame, out of the glenoid towards the humeral head
    glenoid_superior: np.ndarray  # unit, scapula frame, orthogonal to the normal
    theta_max: float  # rad, superior-inferior half-angle
    phi_max: float  # rad, anterior-posterior half-angle
    conoid_origin: np.ndarray  # clavicle frame
    conoid_insertion: np.ndarray  # scapula frame
    conoid_slack: float
    reference_posture: dict[str, float]
    landmarks: dict[str, tuple[str, np.ndarray]]
    wraps: dict[str, WrapSpec]
    muscles: tuple[MuscleSpec, ...]
    extra: dict = field(default_factory=dict)
    topology: Topology = field(default_factory=das4_topology)
    #: the subject's markers placed on a static trial (name -> (bone, position in the bone's
    #: frame, m)); inverse kinematics fits them instead of the landmarks of the same name
    markers: dict = field(default_factory=dict)
    #: where ``markers`` were placed (the static trial and its frames)
    markers_placed_on: str = ""

    def muscle_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)


# --------------------------------------------------------------------------- writing
def _num(x: float, digits: int = 6) -> str:
    """Round to ``digits`` significant digits and print without float noise."""
    x = float(x)
    if x == 0.0:
        return "0.0"
    s = f"{x:.{digits}g}"
    if "e" in s:
        mant, exp = s.split("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}e{int(exp)}"
    if "." not in s:
        s += ".0"
    return s


def _vec(v, digits: int = 6) -> str:
    return "[" + ", ".join(_num(x, digits) for x in np.ravel(v)) + "]"


def _str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _inertia6(i3: np.ndarray) -> list[float]:
    return [i3[0, 0], i3[1, 1], i3[2, 2], i3[0, 1], i3[0, 2], i3[1, 2]]


def write_spec(spec: ModelSpec, path: str | Path, header: str = "") -> None:
    """Write ``spec`` as a musclefit model file (via a temporary file, then moved)."""
    L: list[str] = []
    for line in header.strip("\n").splitlines():
        L.append(("# " + line).rstrip())
    L += ["", "[model]", f"format = {_str(FORMAT)}", f"name = {_str(spec.name)}",
          f"description = {_str(spec.description)}", f"source = {_str(spec.source)}",
          f"citation = {_str(spec.citation)}", f"license = {_str(spec.license)}",
          f"parameter_set = {_str(spec.parameter_set)}",
          f"specific_tension_N_per_cm2 = {_num(spec.specific_tension)}",
          f"muscle_density_g_per_cm3 = {_num(spec.muscle_density)}",
          f"gravity_m_per_s2 = {_vec(spec.gravity)}",
          "# elements whose LMT at the reference posture is below LoM, so LsT = 0 (barrientos2005 set)",
          "tendonless_elements = [" + ", ".join(_str(x) for x in spec.extra.get("lst_clamped_to_zero", ())) + "]"]
    sc = spec.extra.get("scaled")
    if sc:
        L += ["# scaled by musclefit scale (factors in the header)",
              f"scaled_from = {_str(Path(str(sc['template'])).name)}",
              f"scaled_body_mass_kg = {_num(float(sc['body_mass_kg']))}",
              f"scaled_sex = {_str(sc.get('sex', 'male'))}"]
        if sc.get("height_m") is not None:
            L.append(f"scaled_height_m = {_num(float(sc['height_m']))}")
    if spec.extra.get("calibration"):
        L += [f"calibration = {_str(spec.extra['calibration'])}",
              "calibrated_elements = [" + ", ".join(_str(x) for x in spec.extra.get("calibrated_elements", ())) + "]"]
    for b in spec.bones.values():
        L += ["", f"[bones.{b.name}]", f"osim_body = {_str(b.osim_body)}", f"mass_kg = {_num(b.mass)}",
              f"com_m = {_vec(b.com)}", f"inertia_kg_m2 = {_vec(_inertia6(b.inertia))}  # Ixx Iyy Izz Ixy Ixz Iyz about the com"]
        if breaks_triangle(b.inertia):
            L.append('triangle_inequality = "violated in the source"  # principal moments kept as published')
    for j in spec.joints.values():
        L += ["", f"[joints.{j.name}]", f"parent = {_str(j.parent)}", f"child = {_str(j.child)}",
              f"location_in_parent_m = {_vec(j.location)}",
              "coordinates = [" + ", ".join(_str(c) for c in j.coordinates) + "]",
              "axes = [" + ", ".join(_vec(a) for a in j.axes) + "]  # successive, about the moving axes",
              f"default_rad = {_vec(j.default, 12)}",  # all digits: the default posture sets cross-bone scale factors
              "range_rad = [" + ", ".join(_vec(r) for r in j.range) + "]"]
    f = spec.forearm
    L += ["", "[forearm]", "# ulna rotates about the elbow axis (humerus frame), radius about the pronation axis (ulna frame)",
          f"elbow_location_m = {_vec(f.elbow_location)}", f"elbow_axis = {_vec(f.elbow_axis)}",
          f"pronation_location_m = {_vec(f.pronation_location)}", f"pronation_axis = {_vec(f.pronation_axis)}",
          f"default_elbow_flexion_rad = {_num(f.default_elbow_flexion)}",
          f"default_pronation_rad = {_num(f.default_pronation)}",
          f"elbow_range_rad = {_vec(f.elbow_range)}", f"pronation_range_rad = {_vec(f.pronation_range)}"]
    L += ["", "[thorax_ellipsoid]", f"centre_m = {_vec(spec.ellipsoid_centre)}", f"radii_m = {_vec(spec.ellipsoid_radii)}"]
    L += ["", "[contact]", "# scapulothoracic contact points, scapula frame"]
    for k, v in spec.contact_points.items():
        L.append(f"{k}_m = {_vec(v)}")
    L += ["", "[glenoid]", "# scapula frame; normal points out of the glenoid towards the humeral head",
          f"centre_m = {_vec(spec.glenoid_centre)}", f"normal = {_vec(spec.glenoid_normal)}",
          f"superior = {_vec(spec.glenoid_superior)}",
          f"theta_max_deg = {_num(math.degrees(spec.theta_max))}  # superior-inferior",
          f"phi_max_deg = {_num(math.degrees(spec.phi_max))}  # anterior-posterior"]
    L += ["", "[conoid]", f"origin_clavicle_m = {_vec(spec.conoid_origin)}",
          f"insertion_scapula_m = {_vec(spec.conoid_insertion)}", f"slack_length_m = {_num(spec.conoid_slack)}"]
    L += ["", "[reference_posture]", "# model coordinates (rad) at which LsT = LMT - LoM and the contact check hold"]
    for k, v in spec.reference_posture.items():
        L.append(f"{k} = {_num(v, 10)}")
    for k, (bone, pos) in spec.landmarks.items():
        L += ["", f"[landmarks.{k}]", f"bone = {_str(bone)}", f"position_m = {_vec(pos)}"]
    for k, (bone, pos) in spec.markers.items():
        L += ["", f"[markers.{k}]", "# the subject's marker, placed on a static trial (inverse kinematics fits it)",
              f"bone = {_str(bone)}", f"position_m = {_vec(pos)}", f"placed_on = {_str(spec.markers_placed_on)}"]
    for w in spec.wraps.values():
        L += ["", "[[wrap]]", f"name = {_str(w.name)}", f"type = {_str(w.type)}", f"bone = {_str(w.bone)}",
              f"translation_m = {_vec(w.translation)}", f"rotation_xyz_rad = {_vec(w.rotation)}",
              f"quadrant = {_str(w.quadrant)}"]
        if w.radius is not None:
            L.append(f"radius_m = {_num(w.radius)}")
        if w.length is not None:
            L.append(f"length_m = {_num(w.length)}")
        if w.dimensions is not None:
            L.append(f"dimensions_m = {_vec(w.dimensions)}")
    for m in spec.muscles:
        L += ["", "[[muscle]]", f"name = {_str(m.name)}", f"group = {_str(m.group)}", f"part = {_str(m.part)}",
              f"source_part = {_str(m.source_part or m.part)}",
              f"arm_muscle = {'true' if m.arm_muscle else 'false'}",
              f"pcsa_cm2 = {_num(m.pcsa_cm2, 6)}", f"mass_kg = {_num(m.mass_kg, 5)}",
              f"max_isometric_force_N = {_num(m.max_isometric_force, 6)}",
              f"optimal_fiber_length_m = {_num(m.optimal_fiber_length, 7)}",
              f"tendon_slack_length_m = {_num(m.tendon_slack_length, 7)}",
              f"pennation_rad = {_num(m.pennation_angle, 5)}",
              "points = [" + ", ".join("{ bone = %s, position_m = %s }" % (_str(b), _vec(p)) for b, p in m.points) + "]",
              "wraps = [" + ", ".join("{ object = %s, range = [%d, %d] }" % (_str(o), r[0], r[1]) for o, r in m.wraps) + "]"]
    text = "\n".join(L) + "\n"
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


# --------------------------------------------------------------------------- reading
class _V:
    """Validating accessor: every error names the file and the element."""

    def __init__(self, path: str):
        self.path = path

    def err(self, where: str, what: str) -> ModelFileError:
        return ModelFileError(f"{self.path}: {where}: {what}")

    def get(self, d: dict, key: str, where: str):
        if key not in d:
            import difflib

            near = difflib.get_close_matches(key, [str(k) for k in dict.keys(d)], n=1) if isinstance(d, dict) else []
            raise self.err(where, f"missing key {key!r}" + (f" (the table has {near[0]!r}: a misspelling?)"
                                                             if near else ""))
        return d[key]

    def num(self, d: dict, key: str, where: str, positive: bool = False, nonneg: bool = False) -> float:
        v = self.get(d, key, where)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(where, f"{key} must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(where, f"{key} is {v} (NaN or infinite); give a finite value")
        if positive and v <= 0:
            raise self.err(where, f"{key} must be > 0, got {v}")
        if nonneg and v < 0:
            raise self.err(where, f"{key} must be >= 0, got {v}")
        return v

    def vec(self, d: dict, key: str, where: str, n: int | None = 3, unit: bool = False) -> np.ndarray:
        v = self.get(d, key, where)
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise self.err(where, f"{key} must be a list of numbers, got {v!r}") from None
        if n is not None and a.shape != (n,):
            raise self.err(where, f"{key} must have {n} numbers, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise self.err(where, f"{key} holds NaN or infinite values; give finite numbers")
        if unit:
            nrm = np.linalg.norm(a)
            if nrm == 0:
                raise self.err(where, f"{key} is the zero vector")
            a = a / nrm
        return a

    def str_(self, d: dict, key: str, where: str, choices=None) -> str:
        v = self.get(d, key, where)
        if not isinstance(v, str):
            raise self.err(where, f"{key} must be a string")
        if choices is not None and v not in choices:
            raise self.err(where, f"{key} = {v!r} is not one of {', '.join(choices)}")
        return v


def _inertia3(v6: np.ndarray) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = v6
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def load_spec(path: str | Path) -> ModelSpec:
    """Read and validate a musclefit model file.

    Every key must be one the format knows: an unknown key (a misspelling, a key of another
    format) is an error naming its table and the nearest known key.
    """
    path = str(path)
    V = _V(path)
    try:
        with open(path, "rb") as fh:
            d = tomllib.load(fh)
    except FileNotFoundError:
        raise ModelFileError(f"{path}: no such model file") from None
    except IsADirectoryError:
        raise ModelFileError(f"{path}: is a folder; give a model file") from None
    except UnicodeDecodeError:
        raise ModelFileError(f"{path}: not UTF-8 text; a model file is a TOML text file") from None
    except tomllib.TOMLDecodeError as e:
        raise ModelFileError(f"{path}: not a valid TOML model file ({e})") from None
    d = Tracked(d)
    spec = _load(V, path, d)
    known_triangle = {k: "triangle_inequality" in v for k, v in d.get("bones", {}).items()}
    found = unasked(d)
    if found:
        where, key, near = found
        raise ModelFileError(f"{path}: [{where}]: unknown key {key!r}" + (f" (did you mean {near!r}?)" if near else "")
                             + "; remove it or correct its name")
    _check_physics(V, spec, known_triangle)
    return spec


def breaks_triangle(I) -> bool:
    """Whether an inertia matrix's principal moments break I1 + I2 >= I3."""
    e = np.sort(np.linalg.eigvalsh(0.5 * (np.asarray(I, float) + np.asarray(I, float).T)))
    return bool(e[0] + e[1] < e[2] * (1 - 1e-6))


def _check_physics(V: "_V", spec: "ModelSpec", known_triangle: dict) -> None:
    """What a parseable model can still get wrong: signs, ranges, sizes, inertias."""
    g = np.asarray(spec.gravity, float)
    if not 5.0 < np.linalg.norm(g) < 15.0:
        raise V.err("[model]", f"gravity_m_per_s2 = {g.tolist()} has a norm of {np.linalg.norm(g):.3g} m/s^2; give "
                    "the gravity vector in the thorax-fixed ground frame (about 9.81 m/s^2)")
    for b in spec.bones.values():
        I = np.asarray(b.inertia, float)
        ev = np.linalg.eigvalsh(0.5 * (I + I.T))
        if b.mass <= 0 or not np.all(np.isfinite(ev)) or ev.min() <= 0:
            raise V.err(f"[bones.{b.name}]", "mass and inertia must be positive (the inertia positive definite)")
        if breaks_triangle(I) and not known_triangle.get(b.name):
            raise V.err(f"[bones.{b.name}]", f"principal inertias {np.sort(ev).tolist()} break the triangle "
                        "inequality (no rigid body has them); correct them, or keep them as the source gives "
                        "them with triangle_inequality = \"violated in the source\"")
        if np.linalg.norm(b.com) > 1.0:
            raise V.err(f"[bones.{b.name}]", f"com_m {np.asarray(b.com).tolist()} is more than 1 m from the bone's "
                        "origin; give metres")
    for j in spec.joints.values():
        r = np.asarray(j.range, float)
        if np.any(r[:, 0] >= r[:, 1]):
            k = int(np.flatnonzero(r[:, 0] >= r[:, 1])[0])
            raise V.err(f"[joints.{j.name}]", f"range_rad of {j.coordinates[k]} is {r[k].tolist()}: the lower end "
                        "must be below the upper one")
    radii = np.asarray(spec.ellipsoid_radii, float)
    if np.any(radii <= 0.02) or np.any(radii > 0.5):
        raise V.err("[thorax_ellipsoid]", f"radii_m {radii.tolist()} are outside 0.02-0.5 m (a thorax); give metres")
    for m in spec.muscles:
        if not 0.005 <= m.optimal_fiber_length <= 0.6:
            raise V.err(f"muscle {m.name!r}", f"optimal_fiber_length_m = {m.optimal_fiber_length:g} is outside "
                        "0.005-0.6 m; give metres")
        if m.tendon_slack_length > 1.0:
            raise V.err(f"muscle {m.name!r}", f"tendon_slack_length_m = {m.tendon_slack_length:g} is above 1 m")
        if m.max_isometric_force > 1e5:
            raise V.err(f"muscle {m.name!r}", f"max_isometric_force_N = {m.max_isometric_force:g} is above 1e5 N")


def _load(V: "_V", path: str, d) -> ModelSpec:
    m = V.get(d, "model", "file")
    fmt = V.str_(m, "format", "[model]")
    if fmt != FORMAT:
        raise V.err("[model]", f"format {fmt!r} is not {FORMAT!r}; convert the file with this musclefit version")
    pset = V.str_(m, "parameter_set", "[model]", PARAMETER_SETS)

    bones = {}
    bd = V.get(d, "bones", "file")
    for name in ALL_BONES:
        if name not in bd:
            raise V.err("[bones]", f"missing bone {name!r}; the model needs bones {', '.join(ALL_BONES)}")
        b = bd[name]
        w = f"bone {name!r}"
        inert = V.vec(b, "inertia_kg_m2", w, 6)
        bones[name] = Bone(name, V.num(b, "mass_kg", w, nonneg=True), V.vec(b, "com_m", w), _inertia3(inert),
                           b.get("osim_body", ""))
    for name in bd:
        if name not in ALL_BONES:
            raise V.err(f"bone {name!r}", f"unknown bone; musclefit models have bones {', '.join(ALL_BONES)}")

    joints = {}
    jd = V.get(d, "joints", "file")
    expect = {"SC": ("thorax", "clavicle"), "AC": ("clavicle", "scapula"), "GH": ("scapula", "humerus")}
    for name in JOINTS:
        if name not in jd:
            raise V.err("[joints]", f"missing joint {name!r}")
        j = jd[name]
        w = f"joint {name!r}"
        parent, child = V.str_(j, "parent", w), V.str_(j, "child", w)
        if (parent, child) != expect[name]:
            raise V.err(w, f"must join {expect[name][0]} to {expect[name][1]}, got {parent} -> {child}")
        coords = tuple(V.get(j, "coordinates", w))
        axes = np.asarray(V.get(j, "axes", w), float)
        if axes.shape != (len(coords), 3) or not np.all(np.isfinite(axes)):
            raise V.err(w, f"axes must be {len(coords)} finite 3-vectors, got shape {axes.shape}")
        axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        rng = np.asarray(V.get(j, "range_rad", w), float)
        if rng.shape != (len(coords), 2):
            raise V.err(w, "range_rad must give [min, max] for each coordinate")
        joints[name] = JointSpec(name, parent, child, V.vec(j, "location_in_parent_m", w), coords, axes,
                                 V.vec(j, "default_rad", w, len(coords)), rng)
    for name in jd:
        if name not in JOINTS:
            raise V.err(f"joint {name!r}", f"unknown joint; musclefit models have ball joints {', '.join(JOINTS)}")

    f = V.get(d, "forearm", "file")
    forearm = ForearmSpec(V.vec(f, "elbow_location_m", "[forearm]"), V.vec(f, "elbow_axis", "[forearm]", unit=True),
                          V.vec(f, "pronation_location_m", "[forearm]"),
                          V.vec(f, "pronation_axis", "[forearm]", unit=True),
                          V.num(f, "default_elbow_flexion_rad", "[forearm]"), V.num(f, "default_pronation_rad", "[forearm]"),
                          tuple(V.vec(f, "elbow_range_rad", "[forearm]", 2)), tuple(V.vec(f, "pronation_range_rad", "[forearm]", 2)))
    e = V.get(d, "thorax_ellipsoid", "file")
    radii = V.vec(e, "radii_m", "[thorax_ellipsoid]")
    if np.any(radii <= 0):
        raise V.err("[thorax_ellipsoid]", "radii_m must be positive")
    c = V.get(d, "contact", "file")
    contact = {k: V.vec(c, f"{k}_m", "[contact]") for k in ("TS", "AI")}
    g = V.get(d, "glenoid", "file")
    gn = V.vec(g, "normal", "[glenoid]", unit=True)
    gs = V.vec(g, "superior", "[glenoid]", unit=True)
    if abs(gn @ gs) > 1e-4:
        raise V.err("[glenoid]", "superior must be orthogonal to normal")
    gs = gs - (gs @ gn) * gn  # remove the rounding of the file's figures
    gs = gs / np.linalg.norm(gs)
    theta = math.radians(V.num(g, "theta_max_deg", "[glenoid]", positive=True))
    phi = math.radians(V.num(g, "phi_max_deg", "[glenoid]", positive=True))
    if theta >= math.pi / 2 or phi >= math.pi / 2:
        raise V.err("[glenoid]", "theta_max_deg and phi_max_deg must be below 90")
    co = V.get(d, "conoid", "file")
    ref = V.get(d, "reference_posture", "file")
    refp = {k: V.num(ref, k, "[reference_posture]") for k in ref}
    lm = {}
    for k, v in V.get(d, "landmarks", "file").items():
        w = f"landmark {k!r}"
        bone = V.str_(v, "bone", w, ALL_BONES)
        lm[k] = (bone, V.vec(v, "position_m", w))
    markers, placed_on = {}, set()
    for k, v in (d["markers"].items() if "markers" in d else ()):
        w = f"[markers.{k}]"
        if k not in MARKER_NAMES:
            raise V.err(w, f"a marker is one of the landmarks inverse kinematics fits ({', '.join(MARKER_NAMES)})")
        bone = V.str_(v, "bone", w, ("clavicle", "scapula", "humerus"))
        pos = V.vec(v, "position_m", w)
        if np.linalg.norm(pos) > 1.0:
            raise V.err(w, f"position_m {np.asarray(pos).tolist()} is more than 1 m from the bone's origin; give metres")
        markers[k] = (bone, pos)
        placed_on.add(str(v["placed_on"]) if "placed_on" in v else "")

    wraps = {}
    for i, wd in enumerate(d.get("wrap", [])):
        w = f"wrap #{i + 1} ({wd.get('name', '?')!r})"
        name = V.str_(wd, "name", w)
        typ = V.str_(wd, "type", w, WRAP_TYPES)
        bone = V.str_(wd, "bone", w, ALL_BONES)
        kw = dict(name=name, type=typ, bone=bone, translation=V.vec(wd, "translation_m", w),
                  rotation=V.vec(wd, "rotation_xyz_rad", w), quadrant=V.str_(wd, "quadrant", w, QUADRANTS))
        if typ in ("sphere", "cylinder"):
            kw["radius"] = V.num(wd, "radius_m", w, positive=True)
        if typ == "cylinder":
            kw["length"] = V.num(wd, "length_m", w, positive=True)
        if typ == "ellipsoid":
            dims = V.vec(wd, "dimensions_m", w)
            if np.any(dims <= 0):
                raise V.err(w, "dimensions_m must be positive")
            kw["dimensions"] = dims
        if name in wraps:
            raise V.err(w, f"wrap object {name!r} is defined twice")
        wraps[name] = WrapSpec(**kw)

    muscles = []
    seen = set()
    for i, md in enumerate(d.get("muscle", [])):
        w = f"muscle #{i + 1} ({md.get('name', '?')!r})"
        name = V.str_(md, "name", w)
        if name in seen:
            raise V.err(w, "muscle name used twice")
        seen.add(name)
        pts = []
        for k, p in enumerate(V.get(md, "points", w)):
            pw = f"{w} point {k + 1}"
            if not isinstance(p, dict):
                raise V.err(pw, "must be a table { bone = ..., position_m = [x, y, z] }")
            pts.append((V.str_(p, "bone", pw, ALL_BONES), V.vec(p, "position_m", pw)))
        if len(pts) < 2:
            raise V.err(w, "needs at least 2 path points")
        wl = []
        for k, wr in enumerate(md.get("wraps", [])):
            ww = f"{w} wrap {k + 1}"
            obj = V.str_(wr, "object", ww)
            if obj not in wraps:
                raise V.err(ww, f"unknown wrap object {obj!r}; define it in a [[wrap]] table or remove it")
            r = wr.get("range", [-1, -1])
            if len(r) != 2 or not all(isinstance(x, int) for x in r):
                raise V.err(ww, "range must be two integers")
            wl.append((obj, (int(r[0]), int(r[1]))))
        muscles.append(MuscleSpec(
            name=name, group=V.str_(md, "group", w), part=V.str_(md, "part", w), points=tuple(pts), wraps=tuple(wl),
            source_part=str(md.get("source_part", md.get("part", ""))),
            max_isometric_force=V.num(md, "max_isometric_force_N", w, positive=True),
            optimal_fiber_length=V.num(md, "optimal_fiber_length_m", w, positive=True),
            tendon_slack_length=V.num(md, "tendon_slack_length_m", w, nonneg=True),
            pennation_angle=V.num(md, "pennation_rad", w, nonneg=True),
            pcsa_cm2=V.num(md, "pcsa_cm2", w, positive=True), mass_kg=V.num(md, "mass_kg", w, positive=True),
            arm_muscle=bool(md.get("arm_muscle", False))))
    if not muscles:
        raise V.err("file", "no [[muscle]] tables")
    sigma = V.num(m, "specific_tension_N_per_cm2", "[model]", positive=True)
    if pset == "barrientos2005":
        for mu in muscles:
            if abs(mu.max_isometric_force - mu.pcsa_cm2 * sigma) > 1e-4 * mu.max_isometric_force + 1e-3:
                raise V.err(f"muscle {mu.name!r}", f"max_isometric_force_N = {mu.max_isometric_force} is not "
                                                   f"pcsa_cm2 * specific tension = {mu.pcsa_cm2 * sigma:.4f}")
        # the file's F0 is rounded for reading; the model uses F0 = PCSA * sigma exactly
        muscles = [replace(mu, max_isometric_force=mu.pcsa_cm2 * sigma) for mu in muscles]
    return ModelSpec(
        path=path, name=V.str_(m, "name", "[model]"), description=m.get("description", ""),
        source=m.get("source", ""), citation=m.get("citation", ""), license=m.get("license", ""),
        parameter_set=pset, specific_tension=sigma,
        muscle_density=V.num(m, "muscle_density_g_per_cm3", "[model]", positive=True),
        gravity=V.vec(m, "gravity_m_per_s2", "[model]"), bones=bones, joints=joints, forearm=forearm,
        ellipsoid_centre=V.vec(e, "centre_m", "[thorax_ellipsoid]"), ellipsoid_radii=radii,
        contact_points=contact, glenoid_centre=V.vec(g, "centre_m", "[glenoid]"), glenoid_normal=gn,
        glenoid_superior=gs, theta_max=theta, phi_max=phi,
        conoid_origin=V.vec(co, "origin_clavicle_m", "[conoid]"),
        conoid_insertion=V.vec(co, "insertion_scapula_m", "[conoid]"),
        conoid_slack=V.num(co, "slack_length_m", "[conoid]", positive=True),
        reference_posture=refp, landmarks=lm, wraps=wraps, muscles=tuple(muscles),
        topology=das4_topology(tuple(contact)), markers=markers, markers_placed_on="; ".join(sorted(placed_on - {""})),
        extra={"lst_clamped_to_zero": tuple(m.get("tendonless_elements", ())),
               **({"calibration": str(m["calibration"]),
                   "calibrated_elements": tuple(m.get("calibrated_elements", ()))} if "calibration" in m else {}),
               **({"scaled": dict(template=str(m["scaled_from"]),
                                  body_mass_kg=V.num(m, "scaled_body_mass_kg", "[model]", positive=True),
                                  sex=str(m.get("scaled_sex", "male")), height_m=m.get("scaled_height_m"))}
                  if "scaled_from" in m else {})})


def with_specific_tension(spec: ModelSpec, sigma: float) -> ModelSpec:
    """The same model with F0 = PCSA * ``sigma`` (N/cm^2) for every element."""
    if not (math.isfinite(sigma) and sigma > 0):
        raise ModelFileError(f"{spec.path}: specific tension must be a positive number of N/cm^2, got {sigma}")
    if spec.parameter_set != "barrientos2005":
        raise ModelFileError(f"{spec.path}: the specific tension only sets F0 in the 'barrientos2005' parameter set; "
                             f"this model carries {spec.parameter_set!r}")
    ms = tuple(replace(m, max_isometric_force=m.pcsa_cm2 * sigma) for m in spec.muscles)
    return replace(spec, muscles=ms, specific_tension=float(sigma))
