"""OpenSim 4.6's ScaleTool on an ``.osim`` model and a static trial, in a child process.

``python -m musclefit.crosscheck._opensim_scale REQUEST.json``

OpenSim bundles its own libcasadi, so ``opensim`` and ``casadi`` cannot share a process
(see :mod:`musclefit.crosscheck`). This module is two things:

- the **child** (:func:`main`): reads a JSON request, writes an OpenSim ScaleTool setup
  file into the request's ``out_dir``, runs ``ScaleTool(setup).run()`` (GenericModelMaker,
  then ModelScaler; no MarkerPlacer, so no marker is moved), loads the scaled model it
  wrote and prints, as the last line of stdout, a JSON summary whose ``result`` file holds
  the applied scale factors and every scaled quantity per body (see :func:`extract`);
- the **caller's side** (:func:`opensim_scale`, :func:`measurement_set`): standard library
  only at import, safe next to casadi; it runs the child and loads its result.

The request (JSON object):

``model``
    the generic ``.osim`` (absolute path).
``out_dir``
    folder for the setup, the scaled model, the applied scale set, the log and the result.
    ModelScaler joins the setup file's folder and the marker file's name as strings
    (``aPathToSubject + _markerFileName``), so the static trial is copied into this folder
    and named relative to it.
``static_trial``
    a ``.trc`` static trial (needed for ``"measurements"``).
``measurements``
    list of ``{"name", "pairs": [[m1, m2], ...], "bodies": [[body, "XYZ"], ...]}``: one
    OpenSim ``Measurement`` each (factor = mean over pairs of trial distance / model
    distance, the trial distance averaged over the frames of ``time_range``).
``manual_scales``
    ``{body: [sx, sy, sz]}`` for OpenSim's ``manualScale`` step.
``scaling_order``
    e.g. ``["measurements"]`` or ``["manualScale"]``.
``extra_markers``
    ``{name: {"body": body, "location": [x, y, z]}}`` added to the generic model through
    the GenericModelMaker's ``marker_set_file`` (OpenSim's ``Model::updateMarkerSet``),
    so the model file itself stays untouched; used for landmarks such as the midpoint of
    two markers of one body.
``subject_mass``
    kg; ``-1`` (default) leaves the masses as scaling makes them.
``preserve_mass_distribution``
    OpenSim's ``preserve_mass_distribution`` (default true): masses are not scaled by
    the volume factor, then all are multiplied by one factor to reach ``subject_mass``.
``time_range``
    ``[t0, t1]``, default the trial's first and last times.
"""
from __future__ import annotations

import json
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Mapping, Sequence

_MODULE = "musclefit.crosscheck._opensim_scale"


# ---------------------------------------------------------------------------------------
# caller side (no opensim, no casadi)
# ---------------------------------------------------------------------------------------
def measurement_set(measurements: Sequence, bodies_of: Mapping[str, Sequence[str]]) -> list[dict]:
    """An OpenSim measurement set from musclefit-style measurements.

    Parameters
    ----------
    measurements : sequence of (name, pairs, [(bone, axes)])
        As :data:`musclefit.scale.MEASUREMENTS`; ``axes`` a string of ``x``, ``y``, ``z``.
    bodies_of : mapping
        musclefit bone -> the OpenSim bodies it stands for (one for most bones; every
        body distal to the radius for the lumped ``hand``).

    Returns
    -------
    list of dict
        The ``measurements`` entry of a request (see the module docstring).
    """
    out = []
    for name, pairs, targets in measurements:
        bodies = [[body, axes.upper()] for bone, axes in targets for body in bodies_of[bone]]
        out.append({"name": name, "pairs": [list(p) for p in pairs], "bodies": bodies})
    return out


def opensim_scale(request: Mapping[str, Any], timeout: float | None = 600) -> dict[str, Any]:
    """Run OpenSim's ScaleTool on ``request`` in a child process and return its result.

    Parameters
    ----------
    request : mapping
        See the module docstring; ``out_dir`` is created if missing.
    timeout : float, optional
        Seconds before the child is abandoned.

    Returns
    -------
    dict
        The result JSON: what :func:`extract` gives of the scaled model, plus
        ``scale_factors`` (body -> the (x, y, z) factors ScaleTool applied, full precision),
        ``scale_factors_printed`` (the same from its 6-digit ScaleSet file),
        ``measurement_factors`` (measurement -> factor), ``replay_max_abs_diff`` (see
        :func:`_full_precision_factors`), ``opensim_version``; and ``setup``,
        ``scaled_model``, ``scale_set``, ``log``, the paths of the files the child left in
        ``out_dir``.

    Raises
    ------
    musclefit.errors.BackendError
        When the child fails or OpenSim reports that scaling failed.
    """
    from musclefit.crosscheck._child import run_child

    out_dir = Path(request["out_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    req_path = out_dir / "request.json"
    req_path.write_text(json.dumps(dict(request), indent=1))
    summary = run_child([sys.executable, "-m", _MODULE, str(req_path)], "OpenSim ScaleTool", timeout=timeout)
    result = json.loads(Path(summary["result"]).read_text())
    result.update({k: summary[k] for k in ("setup", "scaled_model", "scale_set", "log")})
    return result


# ---------------------------------------------------------------------------------------
# child side
# ---------------------------------------------------------------------------------------
def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    e = ET.SubElement(parent, tag, attrib)
    if text is not None:
        e.text = f" {text} "
    return e


def _num(x: float) -> str:
    return repr(float(x))  # shortest exact decimal: what is written is what OpenSim reads


def _trc_times(path: Path) -> tuple[float, float]:
    """First and last time of a .trc (its Time column, by the one table reader)."""
    from musclefit.motion.table import read_table

    t = read_table(path, "trc", gaps=True).column("Time")
    return float(t[0]), float(t[-1])


def write_marker_set(path: Path, markers: Mapping[str, Mapping]) -> None:
    """An OpenSim 4 ``MarkerSet`` file (for the GenericModelMaker's ``marker_set_file``)."""
    doc = ET.Element("OpenSimDocument", Version="40000")
    ms = _sub(doc, "MarkerSet", name="extra_markers")
    objs = _sub(ms, "objects")
    for name, m in markers.items():
        mk = _sub(objs, "Marker", name=name)
        _sub(mk, "socket_parent_frame", f"/bodyset/{m['body']}")
        _sub(mk, "location", " ".join(_num(v) for v in m["location"]))
        _sub(mk, "fixed", "true")
    _sub(ms, "groups")
    ET.indent(doc)
    ET.ElementTree(doc).write(path, encoding="UTF-8", xml_declaration=True)


def write_setup(req: Mapping[str, Any], out_dir: Path) -> Path:
    """The ScaleTool setup file of a request (OpenSim 4 layout), written into ``out_dir``.

    No ``MarkerPlacer`` element: ``ScaleTool::run`` then skips marker placement and still
    returns true (a MarkerPlacer with ``apply`` false would make it return false).
    """
    order = list(req.get("scaling_order") or ["measurements"])
    doc = ET.Element("OpenSimDocument", Version="40000")
    tool = _sub(doc, "ScaleTool", name=str(req.get("name", "subject")))
    _sub(tool, "mass", _num(req.get("subject_mass", -1.0)))
    _sub(tool, "height", "-1")
    _sub(tool, "age", "-1")
    _sub(tool, "notes", "musclefit cross-check of musclefit.scale against OpenSim's ScaleTool")
    gmm = _sub(tool, "GenericModelMaker", name="")
    _sub(gmm, "model_file", str(Path(req["model"]).resolve()))
    if req.get("extra_markers"):
        write_marker_set(out_dir / "extra_markers.xml", req["extra_markers"])
        _sub(gmm, "marker_set_file", "extra_markers.xml")
    ms = _sub(tool, "ModelScaler", name="")
    _sub(ms, "apply", "true")
    _sub(ms, "scaling_order", " ".join(order))
    mset = _sub(ms, "MeasurementSet", name="measurements")
    objs = _sub(mset, "objects")
    for m in req.get("measurements") or []:
        me = _sub(objs, "Measurement", name=m["name"])
        _sub(me, "apply", "true")
        mps = _sub(me, "MarkerPairSet", name="")
        mpo = _sub(mps, "objects")
        for a, b in m["pairs"]:
            _sub(_sub(mpo, "MarkerPair", name=""), "markers", f"{a} {b}")
        _sub(mps, "groups")
        bss = _sub(me, "BodyScaleSet", name="")
        bso = _sub(bss, "objects")
        for body, axes in m["bodies"]:
            _sub(_sub(bso, "BodyScale", name=body), "axes", " ".join(axes.upper()))
        _sub(bss, "groups")
    _sub(mset, "groups")
    sset = _sub(ms, "ScaleSet", name="manual")
    so = _sub(sset, "objects")
    for body, f in (req.get("manual_scales") or {}).items():
        sc = _sub(so, "Scale", name="")
        _sub(sc, "scales", " ".join(_num(v) for v in f))
        _sub(sc, "segment", body)
        _sub(sc, "apply", "true")
    _sub(sset, "groups")
    if req.get("static_trial"):
        src = Path(req["static_trial"]).resolve()
        dst = out_dir / src.name
        if src != dst.resolve():
            shutil.copyfile(src, dst)
        t0, t1 = req.get("time_range") or _trc_times(dst)
        _sub(ms, "marker_file", dst.name)
        _sub(ms, "time_range", f"{_num(t0)} {_num(t1)}")
    _sub(ms, "preserve_mass_distribution", "true" if req.get("preserve_mass_distribution", True) else "false")
    _sub(ms, "output_model_file", "scaled.osim")
    _sub(ms, "output_scale_file", "scale_set_applied.xml")
    ET.indent(doc)
    path = out_dir / "setup_scale.xml"
    ET.ElementTree(doc).write(path, encoding="UTF-8", xml_declaration=True)
    return path


def read_scale_set(path: Path) -> dict[str, list[float]]:
    """Body -> applied (x, y, z) factors from a ScaleSet file OpenSim printed."""
    out = {}
    for sc in ET.parse(path).getroot().iter("Scale"):
        if sc.findtext("apply", "true").strip().lower() == "true":
            out[sc.findtext("segment").strip()] = [float(v) for v in sc.findtext("scales").split()]
    return out


def _vec(v) -> list[float]:
    return [float(v.get(i)) for i in range(3)]


def extract(osim, model) -> dict[str, Any]:
    """Everything scaling changes, per body, from a loaded OpenSim model.

    Returns
    -------
    dict
        ``total_mass``; ``bodies``: name -> ``mass``, ``mass_center``, ``inertia`` (3 x 3,
        about the centre of mass, body axes), ``wrap_objects`` (name -> ``type``,
        ``translation``, ``rotation``, ``quadrant`` and ``radius`` / ``length`` /
        ``dimensions``); ``joints``: name -> parent and child body, offset translation and
        orientation; ``markers``: name -> body, location; ``muscles``: name -> path
        points (name, body, location) and F0, LoM, LsT. Lengths in m, masses in kg.
    """
    state = model.initSystem()
    out: dict[str, Any] = {"total_mass": float(model.getTotalMass(state)), "bodies": {}, "joints": {},
                           "markers": {}, "muscles": {}}
    bs = model.getBodySet()
    for i in range(bs.getSize()):
        b = bs.get(i)
        I = b.getInertia()
        mom, prod = _vec(I.getMoments()), _vec(I.getProducts())  # (xx, yy, zz), (xy, xz, yz)
        inertia = [[mom[0], prod[0], prod[1]], [prod[0], mom[1], prod[2]], [prod[1], prod[2], mom[2]]]
        wraps = {}
        ws = b.getWrapObjectSet()
        for k in range(ws.getSize()):
            w = ws.get(k)
            kind = w.getConcreteClassName()
            d = {"type": kind[4:].lower(), "translation": _vec(w.get_translation()),
                 "rotation": _vec(w.get_xyz_body_rotation()), "quadrant": w.get_quadrant(),
                 "active": bool(w.get_active())}
            if kind == "WrapSphere":
                d["radius"] = float(osim.WrapSphere.safeDownCast(w).get_radius())
            elif kind == "WrapCylinder":
                c = osim.WrapCylinder.safeDownCast(w)
                d["radius"], d["length"] = float(c.get_radius()), float(c.get_length())
            elif kind == "WrapEllipsoid":
                d["dimensions"] = _vec(osim.WrapEllipsoid.safeDownCast(w).get_dimensions())
            elif kind == "WrapTorus":
                t = osim.WrapTorus.safeDownCast(w)
                d["inner_radius"], d["outer_radius"] = float(t.get_inner_radius()), float(t.get_outer_radius())
            wraps[w.getName()] = d
        out["bodies"][b.getName()] = {"mass": float(b.getMass()), "mass_center": _vec(b.getMassCenter()),
                                      "inertia": inertia, "wrap_objects": wraps}
    js = model.getJointSet()
    for i in range(js.getSize()):
        j = js.get(i)
        rec = {}
        for side, frame in (("parent", j.getParentFrame()), ("child", j.getChildFrame())):
            off = osim.PhysicalOffsetFrame.safeDownCast(frame)
            if off is not None:
                rec[side] = {"body": off.findBaseFrame().getName(), "translation": _vec(off.get_translation()),
                             "orientation": _vec(off.get_orientation())}
            else:  # the joint is attached to the body frame itself
                rec[side] = {"body": frame.getName(), "translation": [0.0, 0.0, 0.0],
                             "orientation": [0.0, 0.0, 0.0]}
        out["joints"][j.getName()] = rec
    mk = model.getMarkerSet()
    for i in range(mk.getSize()):
        m = mk.get(i)
        out["markers"][m.getName()] = {"body": m.getParentFrame().findBaseFrame().getName(),
                                       "location": _vec(m.get_location())}
    mus = model.getMuscles()
    for i in range(mus.getSize()):
        m = mus.get(i)
        pts = m.getGeometryPath().getPathPointSet()
        points = []
        for k in range(pts.getSize()):
            p = pts.get(k)
            pp = osim.PathPoint.safeDownCast(p)
            points.append({"name": p.getName(), "kind": p.getConcreteClassName(),
                           "body": p.getParentFrame().findBaseFrame().getName(),
                           # a fixed point's location; other kinds at the default state
                           "location": _vec(pp.get_location() if pp is not None else p.getLocation(state))})
        out["muscles"][m.getName()] = {"points": points, "max_isometric_force": float(m.getMaxIsometricForce()),
                                       "optimal_fiber_length": float(m.getOptimalFiberLength()),
                                       "tendon_slack_length": float(m.getTendonSlackLength())}
    return out


def _full_precision_factors(osim, tool, req: Mapping[str, Any], out_dir: Path, scaled: dict):
    """The factors ScaleTool applied, to full precision, and a proof that they are.

    ScaleTool prints its applied ScaleSet with 6 significant digits, too few for a 1e-9
    comparison. So the factors are computed again by OpenSim's own code, as
    ``ModelScaler::processModel`` computes them: a ScaleSet of ones for every body,
    ``ModelScaler::computeMeasurementScaleFactor`` on the generic model that
    ``ScaleTool::createModel`` makes (markers added), at its default state, with the trial
    converted to the model's units, each applied by ``Measurement::applyScaleFactor``;
    manual scales copied in. Then a fresh generic model is scaled by that ScaleSet with
    ``Model::scale`` (the call processModel ends with) and its markers and path points
    compared with those of the model ScaleTool wrote: ``replay`` is the largest difference
    (m), 0 when the factors are the ones applied.
    """
    from musclefit.errors import BackendError

    scaler = tool.getModelScaler()
    model = tool.createModel()
    state = model.initSystem()
    model.realizePosition(state)  # as processModel does before measuring
    sset = osim.ScaleSet()
    bodies = [model.getGround().getName()] + [model.getBodySet().get(i).getName()
                                             for i in range(model.getBodySet().getSize())]
    for name in bodies:
        sc = osim.Scale()
        sc.setSegmentName(name)
        sc.setScaleFactors(osim.Vec3(1.0))
        sc.setApply(True)
        sset.cloneAndAppend(sc)
    ratios = {}
    order = scaler.getScalingOrder()
    for i in range(order.getSize()):
        if order.get(i) == "measurements":
            data = osim.MarkerData(str(out_dir / Path(req["static_trial"]).name))
            data.convertToUnits(model.getLengthUnits())
            ms = scaler.getMeasurementSet()
            for j in range(ms.getSize()):
                m = ms.get(j)
                f = scaler.computeMeasurementScaleFactor(state, model, data, m)
                if f != f:  # NaN: OpenSim leaves the measurement out (a marker missing)
                    raise BackendError(f"measurement {m.getName()!r}: OpenSim found no usable marker pair")
                ratios[m.getName()] = float(f)
                m.applyScaleFactor(f, sset)
        elif order.get(i) == "manualScale":
            man = scaler.getScaleSet()
            for j in range(man.getSize()):
                if man.get(j).getApply():
                    for k in range(sset.getSize()):
                        if sset.get(k).getSegmentName() == man.get(j).getSegmentName():
                            sset.get(k).setScaleFactors(man.get(j).getScaleFactors())
    factors = {sset.get(k).getSegmentName(): _vec(sset.get(k).getScaleFactors())
               for k in range(sset.getSize()) if sset.get(k).getSegmentName() in bodies[1:]}
    again = tool.createModel()
    s2 = again.initSystem()
    again.scale(s2, sset, bool(req.get("preserve_mass_distribution", True)), float(req.get("subject_mass", -1.0)))
    other = extract(osim, again)
    replay = 0.0
    for name, mk in scaled["markers"].items():
        replay = max(replay, max(abs(a - b) for a, b in zip(mk["location"], other["markers"][name]["location"])))
    for name, mu in scaled["muscles"].items():
        for p, q in zip(mu["points"], other["muscles"][name]["points"]):
            replay = max(replay, max(abs(a - b) for a, b in zip(p["location"], q["location"])))
    return factors, ratios, replay


def run(req: Mapping[str, Any]) -> dict[str, Any]:
    """Write the setup, run OpenSim's ScaleTool, extract the scaled model (child side).

    Parameters
    ----------
    req : mapping
        The request (module docstring).

    Returns
    -------
    dict
        The summary :func:`main` prints: paths of ``result`` (JSON of :func:`extract` plus
        the factors), ``setup``, ``scaled_model``, ``scale_set``, ``log``, and the
        full-precision ``scale_factors`` and ``measurement_factors``.
    """
    from musclefit.errors import BackendError, ModelFileError, MotionDataError

    model_path = Path(req["model"])
    if not model_path.is_file():
        raise ModelFileError(f"{model_path}: no such .osim model")
    order = list(req.get("scaling_order") or ["measurements"])
    if "measurements" in order:
        trc = Path(req.get("static_trial") or "")
        if not trc.is_file() or trc.suffix.lower() != ".trc":
            raise MotionDataError(f"{trc}: scaling by measurements needs a .trc static trial")
    out_dir = Path(req["out_dir"]).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("scaled.osim", "scale_set_applied.xml", "result.json"):
        (out_dir / stale).unlink(missing_ok=True)
    setup = write_setup(req, out_dir)

    if "casadi" in sys.modules:  # pragma: no cover - guards against misuse
        raise BackendError("_opensim_scale runs in its own process: casadi is loaded here")
    try:
        import opensim as osim  # noqa: PLC0415 - only in the child
    except ImportError as exc:
        raise BackendError(f"the 'opensim' package cannot be imported ({exc}); install musclefit's "
                           "test extra (pip install -e \".[test]\") for OpenSim 4.6") from exc
    log = out_dir / "scale.log"
    log.unlink(missing_ok=True)
    osim.Logger.removeFileSink()
    osim.Logger.addFileSink(str(log))  # the measurement pairs and factors OpenSim reports
    osim.Logger.setLevelString("info")
    # OpenSim prints to stdout too; keep the last line of stdout for our JSON summary
    try:
        tool = osim.ScaleTool(str(setup))
        ok = tool.run()
    except RuntimeError as exc:  # OpenSim::Exception through SWIG
        raise BackendError(f"OpenSim ScaleTool failed: {str(exc).strip()[:2000]} (log {log})") from exc
    scaled = out_dir / "scaled.osim"
    if not ok or not scaled.is_file():
        raise BackendError(f"OpenSim ScaleTool reported failure (run() = {ok}); see {log}")
    osim.Logger.setLevelString("error")
    res = extract(osim, osim.Model(str(scaled)))
    printed = read_scale_set(out_dir / "scale_set_applied.xml")
    factors, ratios, replay = _full_precision_factors(osim, tool, req, out_dir, res)
    worst = max(abs(a - b) / abs(b) for k, f in factors.items() for a, b in zip(printed[k], f))
    if worst > 1e-5:  # the printed file keeps 6 significant digits
        raise BackendError(f"the recomputed scale factors differ from ScaleTool's printed ones by {worst:.3g}")
    res.update(scale_factors=factors, scale_factors_printed=printed, measurement_factors=ratios,
               replay_max_abs_diff=replay)
    res["opensim_version"] = osim.GetVersion() if hasattr(osim, "GetVersion") else osim.__version__
    result = out_dir / "result.json"
    result.write_text(json.dumps(res))
    return {"result": str(result), "setup": str(setup), "scaled_model": str(scaled),
            "scale_set": str(out_dir / "scale_set_applied.xml"), "log": str(log),
            "scale_factors": factors, "measurement_factors": ratios}


def main(argv: Sequence[str] | None = None) -> int:
    """Child entry point: ``python -m musclefit.crosscheck._opensim_scale REQUEST.json``."""
    from musclefit.crosscheck._child import reply, reply_error
    from musclefit.errors import MusclefitError

    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) != 1:
        print("usage: python -m musclefit.crosscheck._opensim_scale REQUEST.json", file=sys.stderr)
        return 2
    try:
        req = json.loads(Path(argv[0]).read_text())
        summary = run(req)
    except MusclefitError as exc:
        return reply_error(exc)
    return reply(summary)


if __name__ == "__main__":
    sys.exit(main())
