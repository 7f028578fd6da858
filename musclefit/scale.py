r"""Scale a shoulder model to a subject (``musclefit scale``, :func:`scale_model`).

What OpenSim's ScaleTool does, with the same semantics, plus what it lacks for the shoulder.

**Scale factors** (per bone, per axis of the bone's frame). A *measurement* is a list of
landmark pairs and the bones and axes it scales; its factor is the mean over its pairs of
(subject distance / model distance) -- OpenSim's ``Measurement`` exactly. The subject
distance is the pair's distance averaged over the frames of the static trial; the model
distance is taken at the model's default posture (the source's default coordinates), as
OpenSim does. Pairs on one bone do not depend on the posture. The default measurement set
(:data:`MEASUREMENTS`; the thorax frame of DAS4 has x lateral, y up, z backwards):

============== ================================================ ==================
measurement    pairs                                            scales
============== ================================================ ==================
thorax_height  IJ-PX, C7-T8, IJC7-PXT8                          thorax y
thorax_depth   IJ-C7, PX-T8, IJ-IJC7                            thorax z
thorax_width   every thorax pair (no lateral landmark exists)   thorax x
clavicle       SC-AC                                            clavicle x y z
scapula        AA-TS, AA-AI, TS-AI                              scapula x y z
humerus        GH-EL, GH-EM, GH-ELEM                            humerus x y z
forearm        the humerus pairs (no wrist landmark is used)    ulna, radius, hand
============== ================================================ ==================

A measurement without any pair the trial has falls back where the anatomy allows (the
clavicle to the mean of thorax and scapula pairs, as the Seth 2019 data have no clavicle
landmarks); for the thorax, scapula and humerus it is an error naming the landmarks needed.
A factor outside [0.5, 2] is refused (a mislabelled landmark or a unit error, not a person).

**What is scaled**: every point a bone carries (joint centres in their parent's frame, path
points, wrap-object origins, landmarks, the thorax ellipsoid's centre and radii, the contact
points, the glenoid centre, the conoid's ends) component-wise by its bone's factors, as
OpenSim scales points; wrap objects' sizes as OpenSim 4 does (a sphere's radius by the mean
factor; a cylinder's radius by the mean of the factors across its axis and its length by
the factor along it; an ellipsoid's radii by the factors along its axes); the conoid's
slack length by the mean factor of its two ends.

**Segment masses**: the humerus, forearm (ulna + radius, shared as in the template) and
hand from the body mass by de Leva (1996, J Biomech 29:1223-1230, Table 4: 2.71 %, 1.62 %,
0.61 % of body mass for men; 2.55 %, 1.38 %, 0.56 % for women), since the template's masses are
those of one cadaver; de Leva has no clavicle or scapula, so theirs are the template's scaled
by body mass / the template's body mass. The template's body mass is estimated from its own
arm by the same table (DAS4: 75.4 kg). Centres of mass are scaled with their bone; inertias
by the affine rule on the second-moment tensor ``J = tr(I)/2 E - I``: ``J' = (m'/m) S J S``.

**Muscles**: LoM and LsT such that each element keeps the template's normalised fibre length
over the range of motion (Modenese et al. 2016, J Biomech 49:141-148, with a rigid tendon):
over ``N`` postures sampled in the coordinate ranges, ``l_k = (L_k - LsT)/LoM`` must match
the template's ``l_k`` in the least-squares sense, which is linear in ``(1/LoM, LsT/LoM)``.
F0 follows muscle volume, taken proportional to body mass: ``F0' = F0 (M'/M) (LoM/LoM')``
(for uniform scaling by s at constant density that is F0 s^2, PCSA growing with area).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .errors import ModelFileError, MotionDataError, MusclefitError

#: (measurement, pairs, [(bone, axes)]): see the module docstring.
MEASUREMENTS = (
    ("thorax_height", (("IJ", "PX"), ("C7", "T8"), ("IJC7", "PXT8")), (("thorax", "y"),)),
    ("thorax_depth", (("IJ", "C7"), ("PX", "T8"), ("IJ", "IJC7")), (("thorax", "z"),)),
    ("thorax_width", (("IJ", "PX"), ("C7", "T8"), ("IJC7", "PXT8"), ("IJ", "C7"), ("PX", "T8"), ("IJ", "IJC7")),
     (("thorax", "x"),)),
    ("scapula", (("AA", "TS"), ("AA", "AI"), ("TS", "AI")), (("scapula", "xyz"),)),
    ("humerus", (("GH", "EL"), ("GH", "EM"), ("GH", "ELEM")), (("humerus", "xyz"),)),
    ("clavicle", (("SC", "AC"),), (("clavicle", "xyz"),)),
    ("forearm", (("GH", "EL"), ("GH", "EM"), ("GH", "ELEM")), (("ulna", "xyz"), ("radius", "xyz"), ("hand", "xyz"))),
)
#: Where a measurement without usable pairs falls back to (pairs of these measurements).
FALLBACK = {"clavicle": ("thorax_width", "scapula")}
FACTOR_RANGE = (0.5, 2.0)
BODY_MASS_RANGE = (10.0, 400.0)  # kg; outside it is a typing error, not a subject
#: de Leva (1996) Table 4, segment mass / body mass.
DE_LEVA = {"male": {"humerus": 0.0271, "forearm": 0.0162, "hand": 0.0061},
           "female": {"humerus": 0.0255, "forearm": 0.0138, "hand": 0.0056}}
MIDPOINTS = {"IJC7": ("IJ", "C7"), "PXT8": ("PX", "T8"), "ELEM": ("EL", "EM")}
ROM_SAMPLE = 400  # postures for the fibre-length fit
ROM_SEED = 2016


@dataclass(frozen=True)
class ScaleReport:
    """What scaling did: factors per bone (x, y, z), each measurement's ratio and pairs, the
    masses, the template's body mass, and the fit of the fibre lengths."""

    factors: dict
    measurements: dict
    body_mass_kg: float
    template_body_mass_kg: float
    masses_kg: dict
    fibre_fit_rms: float  # RMS over elements and postures of the normalised fibre length error
    placement: object = None  # the markers placed on the static trial (musclefit.ik.MarkerPlacement)

    def lines(self) -> list[str]:
        out = [f"body mass {self.body_mass_kg:g} kg (template {self.template_body_mass_kg:.1f} kg)"]
        for b, f in self.factors.items():
            out.append(f"  {b:9s} scale x {f[0]:.4f}  y {f[1]:.4f}  z {f[2]:.4f}  mass {self.masses_kg[b]:.4f} kg")
        for m, d in self.measurements.items():
            out.append(f"  measurement {m}: ratio {d['ratio']:.4f} from {', '.join('-'.join(p) for p in d['pairs'])}"
                       + (f" (fallback: {d['fallback']})" if d.get("fallback") else ""))
        out.append(f"  fibre lengths kept to RMS {self.fibre_fit_rms:.2e} (normalised) over {ROM_SAMPLE} postures")
        if self.placement is not None:
            out.append("  " + self.placement.summary())
        return out


# --------------------------------------------------------------------------- landmarks
def model_landmarks(spec, q: np.ndarray | None = None, factors: dict | None = None) -> dict[str, np.ndarray]:
    """Landmark positions (m, thorax frame) of a model at coordinates ``q`` (default: the
    source's default posture), with the midpoints IJC7, PXT8 and ELEM; with ``factors``
    (bone -> (3,)), those of the model scaled by them (the bones' orientations at given
    coordinates do not depend on their size)."""
    from .model.shoulder import ShoulderModel, build_functions

    model = ShoulderModel(spec=spec, muscles=spec.muscles[:1], functions=build_functions(spec, spec.muscles[:1]))
    if q is None:
        q = np.concatenate([spec.joints[j].default for j in ("SC", "AC", "GH")])
    ori = model.functions["orientations"](np.asarray(q, float))
    Rb = {"thorax": np.eye(3), "clavicle": np.array(ori[0]), "scapula": np.array(ori[1]), "humerus": np.array(ori[2])}
    return _landmarks_at(spec, Rb, factors)


def _landmarks_at(spec, Rb: dict, factors: dict | None) -> dict[str, np.ndarray]:
    f = {b: np.ones(3) for b in spec.bones}
    f.update({b: np.asarray(v, float) for b, v in (factors or {}).items()})
    sc = spec.joints["SC"].location * f["thorax"]
    ac = sc + Rb["clavicle"] @ (spec.joints["AC"].location * f["clavicle"])
    gh = ac + Rb["scapula"] @ (spec.joints["GH"].location * f["scapula"])
    o = {"thorax": np.zeros(3), "clavicle": sc, "scapula": ac, "humerus": gh}
    out = {}
    for name, (bone, p) in spec.landmarks.items():
        if bone in o:
            out[name] = o[bone] + Rb[bone] @ (np.asarray(p) * f[bone])
    for m, (a, b) in MIDPOINTS.items():
        if a in out and b in out:
            out[m] = 0.5 * (out[a] + out[b])
    return out


def _static_distances(positions: dict[str, np.ndarray], source) -> dict[str, np.ndarray]:
    """Landmarks of a static trial (name -> (n, 3) m) with midpoints added; NaN frames kept."""
    pos = {k: np.asarray(v, float).reshape(-1, 3) for k, v in positions.items()}
    for m, (a, b) in MIDPOINTS.items():
        if m not in pos and a in pos and b in pos:
            pos[m] = 0.5 * (pos[a] + pos[b])
    for k, v in pos.items():
        if not np.isfinite(v).any():
            raise MotionDataError(f"{source}: landmark {k!r} has no finite position in any frame of the static trial")
    return pos


def read_static_trial(path, landmarks=None) -> dict[str, np.ndarray]:
    """Landmarks (ISB names -> (n, 3) m) of a static trial: .trc, .c3d, or a landmark CSV
    with columns ``NAME.x, NAME.y, NAME.z`` in metres (one row a frame)."""
    from .motion.trc import _mapping_for, read_c3d, read_trc

    p = Path(path)
    if not p.is_file():
        raise MotionDataError(f"{p}: no such static trial file")
    ext = p.suffix.lower()
    if ext in (".trc", ".c3d"):
        data = read_trc(p) if ext == ".trc" else read_c3d(p)
        mapping = _mapping_for(data.positions, landmarks, p)
        return {mapping[k]: v for k, v in data.positions.items() if k in mapping}
    if ext == ".csv":
        import pandas as pd

        t = pd.read_csv(p, comment="#")
        names = sorted({c[:-2] for c in t.columns if c.endswith((".x", ".y", ".z"))})
        if not names:
            raise MotionDataError(f"{p}: no landmark columns; a landmark CSV has NAME.x, NAME.y, NAME.z in metres")
        out = {}
        for n in names:
            cols = [f"{n}.{a}" for a in "xyz"]
            missing = [c for c in cols if c not in t.columns]
            if missing:
                raise MotionDataError(f"{p}: landmark {n!r} lacks column {missing[0]!r}")
            out[n] = t[cols].to_numpy(float)
        mapping = _mapping_for(out, landmarks, p)
        return {mapping[k]: v for k, v in out.items()}
    raise MotionDataError(f"{p}: a static trial is a .trc, .c3d or landmark .csv file")


# --------------------------------------------------------------------------- factors
def _bones_of(spec, pair) -> set:
    bone = {k: b for k, (b, _) in spec.landmarks.items()}
    for m, (a, c) in MIDPOINTS.items():
        if bone.get(a) == bone.get(c) and a in bone:
            bone[m] = bone[a]
    return {bone.get(x) for x in pair}


def scale_factors(spec, subject: dict[str, np.ndarray] | None = None, sizes: dict[str, float] | None = None,
                  source="static trial", method: str = "exact") -> tuple[dict[str, np.ndarray], dict]:
    """Per-bone (x, y, z) factors from a static trial's landmarks (``subject``) or from
    explicit ``sizes`` (measurement name -> subject distance of its first pair, m).

    ``method="opensim"``: every ratio against the template's distance, as OpenSim's
    ScaleTool computes it. ``"exact"`` (default): the same, except that a measurement whose
    pairs span two bones (the clavicle's SC-AC: AC sits on the scapula) is solved for the
    factor that makes the *scaled* model's distances match, given the other bones' factors
    (OpenSim's ratio would mix in the scapula's size: 0.9 % off for a 15 % size difference).
    """
    if method not in ("exact", "opensim"):
        raise MusclefitError(f"scaling method {method!r}: use 'exact' or 'opensim'")
    from .model.shoulder import ShoulderModel, build_functions

    q0 = np.concatenate([spec.joints[j].default for j in ("SC", "AC", "GH")])
    ori = ShoulderModel(spec=spec, muscles=spec.muscles[:1],
                        functions=build_functions(spec, spec.muscles[:1])).functions["orientations"](q0)
    Rb = {"thorax": np.eye(3), "clavicle": np.array(ori[0]), "scapula": np.array(ori[1]), "humerus": np.array(ori[2])}
    model = _landmarks_at(spec, Rb, None)
    subj = _static_distances(subject, source) if subject is not None else {}
    factors = {b: np.ones(3) for b in spec.bones}
    report: dict = {}
    ratios: dict[str, float] = {}
    pending: list = []
    for name, pairs, targets in MEASUREMENTS:
        used, r = [], []
        if sizes is not None and name in sizes:
            a, b = next((p for p in pairs if p[0] in model and p[1] in model))
            d_model = float(np.linalg.norm(model[a] - model[b]))
            r, used = [float(sizes[name]) / d_model], [(a, b)]
        else:
            for a, b in pairs:
                if a in subj and b in subj and a in model and b in model:
                    d = np.linalg.norm(subj[a] - subj[b], axis=1)
                    d = d[np.isfinite(d)]
                    if d.size:
                        r.append(float(np.mean(d)) / float(np.linalg.norm(model[a] - model[b])))
                        used.append((a, b))
        fallback = None
        if not r:
            if subject is None and sizes is not None:
                continue  # explicit sizes: what is not given stays 1 (or its fallback below)
            if name in FALLBACK and all(f in ratios for f in FALLBACK[name]):
                fallback = " and ".join(FALLBACK[name])
                r = [ratios[f] for f in FALLBACK[name]]
            elif name == "forearm" and "humerus" in ratios:
                fallback, r = "humerus", [ratios["humerus"]]
            else:
                need = sorted({x for p in pairs for x in p})
                have = sorted(subj)
                raise MotionDataError(f"{source}: measurement {name!r} needs one of the landmark pairs "
                                      f"{', '.join('-'.join(p) for p in pairs)} (landmarks {', '.join(need)}); "
                                      f"the trial has {', '.join(have) or 'none'}")
        ratio = float(np.mean(r))
        lo, hi = FACTOR_RANGE
        if not (lo <= ratio <= hi):
            raise MotionDataError(f"{source}: measurement {name!r} gives a scale factor of {ratio:.3g} (pairs "
                                  f"{', '.join('-'.join(p) for p in used) or fallback}), outside [{lo:g}, {hi:g}]: a "
                                  "mislabelled landmark or a unit error? check the trial's units and labels")
        ratios[name] = ratio
        report[name] = dict(ratio=ratio, pairs=used, fallback=fallback)
        for bone, axes in targets:
            for ax in axes:
                factors[bone]["xyz".index(ax)] = ratio
        cross = [p for p in used if len(_bones_of(spec, p)) > 1]
        if method == "exact" and cross and fallback is None and len(targets) == 1 and targets[0][1] == "xyz":
            pending.append((name, targets[0][0], used))
    # cross-bone measurements, solved with every other factor known (1-D root on the bone's factor)
    from scipy.optimize import brentq

    for name, bone, used in pending:
        want = [float(np.nanmean(np.linalg.norm(subj[a] - subj[b], axis=1))) if sizes is None or name not in sizes
                else float(sizes[name]) for a, b in used]

        def mismatch(k, bone=bone, used=used, want=want):
            f = {**factors, bone: np.full(3, k)}
            lm = _landmarks_at(spec, Rb, f)
            return float(np.mean([w / np.linalg.norm(lm[a] - lm[b]) for (a, b), w in zip(used, want)])) - 1.0

        lo, hi = FACTOR_RANGE
        try:
            k = brentq(mismatch, lo, hi, xtol=1e-12)
        except ValueError:
            raise MotionDataError(f"{source}: measurement {name!r}: no {bone} size in [{lo:g}, {hi:g}] matches the "
                                  f"trial's {', '.join('-'.join(p) for p in used)} distance") from None
        factors[bone][:] = k
        report[name]["ratio"] = k
        report[name]["solved"] = "given the other bones' factors"
    return factors, report


# --------------------------------------------------------------------------- applying
def _wrap_frame_factors(w, s: np.ndarray) -> np.ndarray:
    """The stretch of each axis of a wrap object's frame under the bone's factors ``s``."""
    from .spatial import rot_xyz

    R = rot_xyz(np.asarray(w.rotation, float))  # wrap axes in the bone frame (columns)
    return np.linalg.norm(s[:, None] * R, axis=0)


def _scale_wrap(w, s):
    f = _wrap_frame_factors(w, s)
    out = dict(translation=np.asarray(w.translation) * s)
    if w.type == "sphere":
        out["radius"] = w.radius * float(np.mean(s))
    elif w.type == "cylinder":
        out["radius"] = w.radius * float(np.mean(f[:2]))
        out["length"] = w.length * float(f[2])
    elif w.type == "ellipsoid":
        out["dimensions"] = np.asarray(w.dimensions) * f
    return replace(w, **out)


def _scale_inertia(I: np.ndarray, mass_ratio: float, s: np.ndarray) -> np.ndarray:
    J = 0.5 * np.trace(I) * np.eye(3) - I
    Js = mass_ratio * (s[:, None] * J * s[None, :])
    return np.trace(Js) * np.eye(3) - Js


def template_body_mass(spec, sex: str = "male") -> float:
    """The template's body mass implied by its arm segments and de Leva's table."""
    f = DE_LEVA[sex]
    arm = spec.bones["humerus"].mass + spec.bones["ulna"].mass + spec.bones["radius"].mass + spec.bones["hand"].mass
    return arm / (f["humerus"] + f["forearm"] + f["hand"])


def _fibre_fit(spec_t, spec_s) -> tuple[list, float]:
    """LoM', LsT' per element keeping the template's normalised fibre lengths (linear LS)."""
    from .model.shoulder import build_functions

    rng = np.random.default_rng(ROM_SEED)
    R = np.vstack([spec_t.joints[j].range for j in ("SC", "AC", "GH")])
    q = rng.uniform(R[:, 0], R[:, 1], size=(ROM_SAMPLE, 9))
    fa = spec_t.forearm
    Lt = np.array(build_functions(spec_t, spec_t.muscles)["lengths"].map(ROM_SAMPLE)(
        q.T, fa.default_elbow_flexion, fa.default_pronation))
    Ls = np.array(build_functions(spec_s, spec_s.muscles)["lengths"].map(ROM_SAMPLE)(
        q.T, fa.default_elbow_flexion, fa.default_pronation))
    out, err = [], []
    for i, m in enumerate(spec_t.muscles):
        lt = (Lt[i] - m.tendon_slack_length) / m.optimal_fiber_length
        A = np.column_stack([Ls[i], -np.ones(ROM_SAMPLE)])  # l = a L - b, a = 1/LoM, b = LsT/LoM
        (a, b), *_ = np.linalg.lstsq(A, lt, rcond=None)
        if not (a > 0 and math.isfinite(a)):
            lom, lst = m.optimal_fiber_length, m.tendon_slack_length  # degenerate: keep the template's
        else:
            lom, lst = 1.0 / a, b / a
        if lst < 0:  # no negative tendon: refit LoM alone with LsT = 0
            lst = 0.0
            lom = float(Ls[i] @ Ls[i] / (Ls[i] @ lt))
        out.append((lom, lst))
        err.append((Ls[i] - lst) / lom - lt)
    return out, float(np.sqrt(np.mean(np.square(err))))


def scale_model(model="das4_shoulder", body_mass_kg: float | None = None, *, static_trial=None,
                landmarks=None, sizes: dict[str, float] | None = None, height_m: float | None = None,
                sex: str = "male", name: str = "subject", out=None, method: str = "exact",
                place_markers: bool = True):
    """Scale a model to a subject; return ``(spec, report)`` and write ``out`` if given.

    Parameters
    ----------
    model : str or path
        Template model name or file (default ``das4_shoulder``).
    body_mass_kg : float
        The subject's body mass (required).
    static_trial : path or dict, optional
        A .trc / .c3d / landmark CSV of a static trial, or a dict of ISB landmark name ->
        (n, 3) positions in metres.
    sizes : dict, optional
        Explicit subject distances (m) by measurement name (its first pair) instead of a trial.
    height_m : float, optional
        Without a trial or sizes: uniform geometric scaling by height / the template's height,
        estimated from its humerus length (GH to the elbow centre) as 0.186 of the stature
        (Drillis & Contini 1966). Recorded either way.
    sex : {"male", "female"}
        Which column of de Leva's table.
    method : {"exact", "opensim"}
        How cross-bone measurements are computed (see :func:`scale_factors`).
    place_markers : bool
        With a static trial file: after scaling, place the subject's markers on the scaled
        model at the static posture, as OpenSim's ScaleTool does with its MarkerPlacer
        (:func:`musclefit.ik.place_markers`); they are written as ``[markers]`` and inverse
        kinematics fits them instead of the bony landmarks (which still define the ISB
        frames). Only for a .trc or .c3d file: a landmark CSV or an in-memory trial (a dict)
        scales the model without placing markers.
    """
    from .model import resolve_model
    from .model.spec import load_spec, write_spec

    if body_mass_kg is None or not isinstance(body_mass_kg, (int, float)) or not math.isfinite(body_mass_kg) \
            or body_mass_kg <= 0:
        raise MusclefitError(f"body mass {body_mass_kg!r}: give the subject's body mass in kg (> 0)")
    lo, hi = BODY_MASS_RANGE
    if not (lo <= body_mass_kg <= hi):
        raise MusclefitError(f"body mass {body_mass_kg:g} kg is outside [{lo:g}, {hi:g}] kg: a typing or unit "
                             "error? give the mass in kilograms")
    if sex not in DE_LEVA:
        raise MusclefitError(f"sex {sex!r}: use 'male' or 'female' (the columns of de Leva 1996)")
    path = resolve_model(model) if not hasattr(model, "spec") else Path(model.spec.path)
    spec_t = load_spec(path)
    subject = None
    src = "static trial"
    if static_trial is not None:
        if isinstance(static_trial, dict):
            subject = static_trial
        else:
            subject, src = read_static_trial(static_trial, landmarks), str(static_trial)
    if subject is not None or sizes is not None:
        factors, mrep = scale_factors(spec_t, subject, sizes, src, method=method)
    else:
        factors, mrep = {b: np.ones(3) for b in spec_t.bones}, {}
        if height_m is not None:
            if not (math.isfinite(height_m) and 0.5 <= height_m <= 2.5):
                raise MusclefitError(f"height {height_m!r} m: give the stature in metres (0.5 to 2.5)")
            h_t = float(np.linalg.norm(spec_t.forearm.elbow_location)) / 0.186
            s = height_m / h_t
            if not (FACTOR_RANGE[0] <= s <= FACTOR_RANGE[1]):
                raise MusclefitError(f"height {height_m:g} m against the template's {h_t:.2f} m gives a factor "
                                     f"{s:.3g} outside {FACTOR_RANGE}")
            factors = {b: np.full(3, s) for b in spec_t.bones}
            mrep = {"height": dict(ratio=s, pairs=[], fallback=f"template stature {h_t:.3f} m from its humerus")}
    spec_s, report = apply_scaling(spec_t, factors, body_mass_kg, sex=sex, name=name, measurements=mrep,
                                   template_path=path, height_m=height_m)
    if place_markers and static_trial is not None and not isinstance(static_trial, dict) \
            and Path(static_trial).suffix.lower() in (".trc", ".c3d"):
        placement = _place_on_static(spec_s, static_trial, landmarks)
        spec_s = replace(spec_s, markers=placement.markers, markers_placed_on=placement.source)
        report = replace(report, placement=placement)
    if out is not None:
        out = Path(out)
        if out.suffix.lower() != ".toml":
            raise MusclefitError(f"{out}: a musclefit model file ends in .toml")
        if out.exists() and out.resolve() == Path(path).resolve():
            raise MusclefitError(f"{out}: is the template model; write the scaled model to another file")
        write_spec(replace(spec_s, path=str(out)), out, _header(spec_t, report, path))
    return spec_s, report


def _place_on_static(spec, path, landmarks=None):
    """The subject's markers placed on ``spec`` at the static trial ``path``'s posture."""
    from .ik import place_markers, read_landmarks
    from .model.shoulder import ShoulderModel, build_functions

    bare = replace(spec, markers={}, markers_placed_on="")  # the static posture from the bony landmarks
    model = ShoulderModel(spec=bare, muscles=bare.muscles[:1], functions=build_functions(bare, bare.muscles[:1]))
    inp = read_landmarks(model, path, landmarks=landmarks)
    return place_markers(model, inp.positions, source=f"{Path(path).name} (static trial, {len(inp.time)} frames)")


def apply_scaling(spec_t, factors: dict, body_mass_kg: float, *, sex: str = "male", name: str = "subject",
                  measurements: dict | None = None, template_path=None, height_m=None):
    """The template ``spec_t`` scaled by per-bone ``factors`` (bone -> (3,)) to a subject of
    ``body_mass_kg`` (module docstring); returns ``(spec, report)``."""
    path = template_path or spec_t.path
    mrep = measurements or {}
    M_t = template_body_mass(spec_t, sex)
    mass_ratio = body_mass_kg / M_t
    fr = DE_LEVA[sex]
    fore_t = spec_t.bones["ulna"].mass + spec_t.bones["radius"].mass
    mass = {b: spec_t.bones[b].mass * mass_ratio for b in spec_t.bones}
    mass["humerus"] = fr["humerus"] * body_mass_kg
    mass["hand"] = fr["hand"] * body_mass_kg
    for b in ("ulna", "radius"):
        mass[b] = fr["forearm"] * body_mass_kg * spec_t.bones[b].mass / fore_t
    S = {b: np.asarray(factors.get(b, np.ones(3)), float) * np.ones(3) for b in spec_t.bones}
    bones = {b: replace(v, mass=float(mass[b]), com=np.asarray(v.com) * S[b],
                        inertia=_scale_inertia(np.asarray(v.inertia), mass[b] / v.mass, S[b]))
             for b, v in spec_t.bones.items()}
    joints = {j: replace(v, location=np.asarray(v.location) * S[v.parent]) for j, v in spec_t.joints.items()}
    forearm = replace(spec_t.forearm, elbow_location=np.asarray(spec_t.forearm.elbow_location) * S["humerus"],
                      pronation_location=np.asarray(spec_t.forearm.pronation_location) * S["ulna"])
    wraps = {k: _scale_wrap(w, S[w.bone]) for k, w in spec_t.wraps.items()}
    sc = S["scapula"]
    n = np.asarray(spec_t.glenoid_normal) / sc
    n /= np.linalg.norm(n)
    sup = np.asarray(spec_t.glenoid_superior) * sc
    sup -= (sup @ n) * n
    sup /= np.linalg.norm(sup)
    muscles = tuple(replace(m, points=tuple((b, np.asarray(p) * S[b]) for b, p in m.points)) for m in spec_t.muscles)
    spec_s = replace(
        spec_t, name=name, path="", bones=bones, joints=joints, forearm=forearm, wraps=wraps,
        ellipsoid_centre=np.asarray(spec_t.ellipsoid_centre) * S["thorax"],
        ellipsoid_radii=np.asarray(spec_t.ellipsoid_radii) * S["thorax"],
        contact_points={k: np.asarray(p) * sc for k, p in spec_t.contact_points.items()},
        glenoid_centre=np.asarray(spec_t.glenoid_centre) * sc, glenoid_normal=n, glenoid_superior=sup,
        conoid_origin=np.asarray(spec_t.conoid_origin) * S["clavicle"], conoid_insertion=np.asarray(
            spec_t.conoid_insertion) * sc,
        conoid_slack=spec_t.conoid_slack * 0.5 * (float(np.mean(S["clavicle"])) + float(np.mean(sc))),
        landmarks={k: (b, np.asarray(p) * S[b]) for k, (b, p) in spec_t.landmarks.items()},
        markers={k: (b, np.asarray(p) * S[b]) for k, (b, p) in spec_t.markers.items()},
        muscles=muscles,
        description=f"{spec_t.description}; scaled to a subject of {body_mass_kg:g} kg by musclefit scale",
    )
    fits, rms = _fibre_fit(spec_t, spec_s)
    ms = []
    for m, (lom, lst) in zip(spec_s.muscles, fits):
        f0 = m.max_isometric_force * mass_ratio * (m.optimal_fiber_length / lom)
        ms.append(replace(m, optimal_fiber_length=float(lom), tendon_slack_length=float(lst),
                          max_isometric_force=float(f0), mass_kg=m.mass_kg * mass_ratio,
                          pcsa_cm2=m.pcsa_cm2 * mass_ratio * (m.optimal_fiber_length / lom)))
    spec_s = replace(spec_s, muscles=tuple(ms), extra={**spec_t.extra, "scaled": dict(
        template=str(path), body_mass_kg=body_mass_kg, height_m=height_m, sex=sex,
        factors={b: [round(float(x), 6) for x in f] for b, f in S.items()})})
    report = ScaleReport({b: S[b] for b in ("thorax", "clavicle", "scapula", "humerus", "ulna", "radius", "hand")},
                         mrep, float(body_mass_kg), float(M_t), {b: float(v) for b, v in mass.items()}, rms)
    return spec_s, report


def _header(spec_t, report: ScaleReport, template_path) -> str:
    lines = [f"musclefit model file, scaled from {Path(template_path).name} by `musclefit scale`.",
             "Do not edit by hand: scale again from the template.", ""]
    lines += report.lines()
    lines += ["", "Template licence and credit (kept as required):"]
    text = Path(template_path).read_text(encoding="utf-8", errors="replace").splitlines()
    for ln in text:
        if not ln.startswith("#"):
            break
        lines.append(ln[1:].lstrip() if ln.startswith("# ") else ln[1:])
    return "\n".join(lines)


def scaled_model_file(template, body_mass_kg: float, sex: str = "male") -> Path:
    """A mass-only scaled model (``musclefit solve --body-mass-kg``), written once into the
    model cache folder under a name derived from its inputs, and its path."""
    import hashlib

    from . import __version__
    from .model import cache_dir, resolve_model

    path = resolve_model(template)
    key = hashlib.sha256(path.read_bytes() + f"|{body_mass_kg!r}|{sex}|{__version__}".encode()).hexdigest()[:16]
    out = cache_dir() / "scaled" / f"mass-{key}.toml"
    if not out.exists():
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise MusclefitError(f"{out.parent}: cannot create the folder for the scaled model ({e.strerror}); "
                                 "set MUSCLEFIT_CACHE to a writable folder or use musclefit scale -o FILE") from None
        import os

        tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.toml")
        name = f"{Path(path).stem}_{body_mass_kg:g}kg".replace(".", "p")
        try:
            scale_model(path, body_mass_kg, sex=sex, name=name, out=tmp)
            tmp.replace(out)
        finally:
            if tmp.exists():
                tmp.unlink()
    return out


def scale_command(args) -> int:
    """``musclefit scale``: write a scaled model file and print what was done."""
    out = Path(args.output)
    if out.exists() and not args.force:
        from .filekinds import kind_of

        if kind_of(out) != "model":
            raise MusclefitError(f"{out}: exists and is not a musclefit model file; choose another -o")
    sizes = None
    if args.size:
        sizes = {}
        for item in args.size:
            k, _, v = item.partition("=")
            try:
                sizes[k.strip()] = float(v)
            except ValueError:
                raise MusclefitError(f"--size {item!r}: give MEASUREMENT=METRES, e.g. humerus=0.31") from None
            if k.strip() not in {m for m, _, _ in MEASUREMENTS}:
                raise MusclefitError(f"--size {item!r}: unknown measurement {k.strip()!r}; known: "
                                     f"{', '.join(m for m, _, _ in MEASUREMENTS)}")
    tmp = out.with_name(f".{out.name}.tmp.toml")
    try:
        spec, report = scale_model(args.model or "das4_shoulder", args.body_mass_kg, static_trial=args.static,
                                   sizes=sizes, height_m=args.height_m, sex=args.sex, name=args.name or out.stem,
                                   out=tmp, place_markers=not getattr(args, "no_place_markers", False))
        tmp.replace(out)
    except (MusclefitError, ModelFileError):
        raise
    finally:
        if tmp.exists():
            tmp.unlink()
    print(f"wrote {out}: {len(spec.muscles)} elements")
    print("\n".join(report.lines()))
    return 0
