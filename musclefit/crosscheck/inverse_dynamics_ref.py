"""OpenSim inverse dynamics of a recorded trial, run as a separate process.

``python -m musclefit.crosscheck.inverse_dynamics_ref request.json``

Like :mod:`musclefit.crosscheck.opensim_ref` this file imports ``opensim`` and never
casadi (OpenSim bundles its own libcasadi; the two cannot share a process). It exchanges
data through files: ``request.json`` in, an ``.npz`` out, a one-line JSON summary on stdout.

Request keys
------------
``model``: .osim path; ``ik``: inverse-kinematics .mot (coordinates, degrees or radians as
its header says); ``out``: .npz to write; ``workdir``: folder for the tool's files;
``cutoff_hz``: the InverseDynamicsTool's low-pass cut-off for the coordinates (< 0: none);
``decimate``: keep every k-th row of the IK (mimics a lower sampling rate);
``hold``: coordinate-name prefixes held at their mean over the trial (``["ground_thorax"]``:
the thorax does not move, as musclefit assumes); ``joint``: the joint whose net moment is
wanted (``"GlenoHumeral"``), ``parent_body``, ``child_body`` of it.

What is computed
----------------
OpenSim's ``InverseDynamicsTool`` (pads the coordinates, a 3rd-order Butterworth IIR
low-pass at the cut-off, GCV quintic splines for their derivatives, Simbody inverse
dynamics; every force of the model disabled: ``excluded_forces = All``) twice: with the
model's gravity (``tau``) and with gravity zero (``tau_inertial``), so the gravity part is
their difference (inverse dynamics is linear in g).

A joint whose coordinates are rotations about axes through one centre (the Seth model's
GlenoHumeral: plane_elv, shoulder_elv, axial_rot) turns the child with
:math:`\\omega_{rel} = \\sum_j a_j \\dot q_j`, and its generalised forces are the
projections :math:`\\tau_j = a_j \\cdot M` of the net moment :math:`M` about the centre
that the parent must apply to everything distal. The axes :math:`a_j` (ground frame) are
read per frame from the model (child's angular velocity relative to the parent with the
speed of coordinate j set to 1, all others 0, at the recorded posture), and
:math:`M = A^{-T} \\tau` with :math:`A = [a_1\\, a_2\\, a_3]`.

Output arrays: ``time`` (n,), ``tau``, ``tau_inertial`` (n, 3) [N m], ``axes`` (n, 3, 3)
(columns :math:`a_j`, ground), ``moment``, ``moment_inertial``, ``moment_gravity`` (n, 3)
[N m, ground], ``centre`` (n, 3) joint centre in ground [m], ``coordinates`` (names), and
``distal_mass`` [kg].
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from musclefit.crosscheck._child import reply, reply_error
from musclefit.crosscheck._sto import read_storage
from musclefit.errors import BackendError, ModelFileError, MotionDataError, MusclefitError


def _opensim():
    if "casadi" in sys.modules:  # pragma: no cover - guards against misuse
        raise BackendError("inverse_dynamics_ref was imported next to casadi; run it as a subprocess")
    try:
        import opensim  # noqa: PLC0415
    except ImportError as exc:
        raise BackendError(f"the 'opensim' package cannot be imported ({exc}); install OpenSim 4.6") from exc
    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString("error")
    return opensim


def _write_mot(path: Path, labels, data, in_degrees: bool) -> None:
    lines = [path.stem, "version=1", f"nRows={data.shape[0]}", f"nColumns={data.shape[1]}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(labels)]
    lines += ["\t".join(f"{v:.10g}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")


def _run_tool(osim, model_path: Path, mot: Path, workdir: Path, name: str, cutoff: float,
              t0: float, t1: float, gravity_off: bool) -> tuple[list, np.ndarray]:
    model = osim.Model(str(model_path))
    if gravity_off:
        model.setGravity(osim.Vec3(0.0, 0.0, 0.0))
    model.initSystem()
    tool = osim.InverseDynamicsTool()
    tool.setModel(model)
    tool.setCoordinatesFileName(str(mot))
    tool.setLowpassCutoffFrequency(float(cutoff))
    tool.setStartTime(t0)
    tool.setEndTime(t1)
    excluded = osim.ArrayStr()
    excluded.append("All")
    tool.setExcludedForces(excluded)
    tool.setResultsDir(str(workdir))
    tool.setOutputGenForceFileName(name)
    if not tool.run():
        raise BackendError(f"OpenSim's InverseDynamicsTool failed on {mot}")
    labels, data, _ = read_storage(workdir / name)
    return labels, data


def _axes(osim, model_path: Path, labels, data, in_degrees: bool, joint: str, parent: str, child: str):
    model = osim.Model(str(model_path))
    state = model.initSystem()
    cs = model.getCoordinateSet()
    coords = {cs.get(i).getName(): cs.get(i) for i in range(cs.getSize())}
    jt = model.getJointSet().get(joint)
    names = [jt.get_coordinates(i).getName() for i in range(jt.numCoordinates())]
    pb, cb = model.getBodySet().get(parent), model.getBodySet().get(child)
    col = {c: labels.index(c) for c in coords if c in labels}
    rot = {c: coords[c].getMotionType() == osim.Coordinate.Rotational for c in coords}
    n = data.shape[0]
    axes = np.empty((n, 3, 3))
    centre = np.empty((n, 3))
    for i in range(n):
        for c, k in col.items():
            v = data[i, k]
            coords[c].setValue(state, math.radians(v) if (in_degrees and rot[c]) else v, False)
        model.realizePosition(state)
        p = jt.getChildFrame().getPositionInGround(state)
        centre[i] = [p.get(0), p.get(1), p.get(2)]
        for j, name in enumerate(names):
            for c in coords.values():
                c.setSpeedValue(state, 0.0)
            coords[name].setSpeedValue(state, 1.0)
            model.realizeVelocity(state)
            wc = cb.getAngularVelocityInGround(state)
            wp = pb.getAngularVelocityInGround(state)
            axes[i, :, j] = [wc.get(k) - wp.get(k) for k in range(3)]
    mass = 0.0
    # everything distal of the joint's child: the child and the bodies its joints carry
    distal = {child}
    js = model.getJointSet()
    changed = True
    while changed:
        changed = False
        for k in range(js.getSize()):
            j = js.get(k)
            par = j.getParentFrame().findBaseFrame().getName()
            ch = j.getChildFrame().findBaseFrame().getName()
            if par in distal and ch not in distal:
                distal.add(ch)
                changed = True
    bs = model.getBodySet()
    for k in range(bs.getSize()):
        if bs.get(k).getName() in distal:
            mass += bs.get(k).getMass()
    return names, axes, centre, mass


def run(request: dict) -> dict:
    osim = _opensim()
    t_start = time.perf_counter()
    model_path = Path(request["model"])
    if not model_path.is_file():
        raise ModelFileError(f"model file '{model_path}' does not exist")
    ik = Path(request["ik"])
    workdir = Path(request["workdir"])
    workdir.mkdir(parents=True, exist_ok=True)
    labels, data, header = read_storage(ik)
    in_degrees = header.get("inDegrees", "no").lower() == "yes"
    k = int(request.get("decimate", 1))
    if k < 1:
        raise MotionDataError(f"decimate must be >= 1, got {k}")
    data = data[::k].copy()
    held = []
    for prefix in request.get("hold", []):
        for j, name in enumerate(labels):
            if name.startswith(prefix):
                data[:, j] = data[:, j].mean()
                held.append(name)
    mot = workdir / f"{ik.stem}_input.mot"
    _write_mot(mot, labels, data, in_degrees)
    t0, t1 = float(data[0, 0]), float(data[-1, 0])
    cutoff = float(request.get("cutoff_hz", -1.0))
    lab_g, tau_g = _run_tool(osim, model_path, mot, workdir, f"{ik.stem}_id.sto", cutoff, t0, t1, False)
    lab_0, tau_0 = _run_tool(osim, model_path, mot, workdir, f"{ik.stem}_id_nogravity.sto", cutoff, t0, t1, True)
    joint = request.get("joint", "GlenoHumeral")
    names, axes, centre, mass = _axes(osim, model_path, labels, data, in_degrees, joint,
                                      request.get("parent_body", "scapula"), request.get("child_body", "humerus"))

    def pick(lab, tau):
        cols = []
        for name in names:
            key = next((c for c in (f"{name}_moment", f"{name}_force") if c in lab), None)
            if key is None:
                raise BackendError(f"the inverse dynamics output has no column for {name}")
            cols.append(lab.index(key))
        return tau[:, cols]

    if tau_g.shape[0] != data.shape[0]:
        raise BackendError(f"the inverse dynamics output has {tau_g.shape[0]} rows for {data.shape[0]} frames")
    tau = pick(lab_g, tau_g)
    tau_in = pick(lab_0, tau_0)
    AT = np.swapaxes(axes, 1, 2)
    moment = np.linalg.solve(AT, tau[..., None])[..., 0]
    moment_in = np.linalg.solve(AT, tau_in[..., None])[..., 0]
    out = Path(request["out"])
    np.savez(out, time=tau_g[:, lab_g.index("time")], tau=tau, tau_inertial=tau_in, axes=axes, moment=moment,
             moment_inertial=moment_in, moment_gravity=moment - moment_in, centre=centre,
             coordinates=np.array(names), distal_mass=mass, held=np.array(held))
    return {"frames": int(data.shape[0]), "coordinates": names, "held": held, "distal_mass_kg": mass,
            "cutoff_hz": cutoff, "decimate": k, "wall_time_s": time.perf_counter() - t_start, "out": str(out)}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m musclefit.crosscheck.inverse_dynamics_ref request.json", file=sys.stderr)
        return 2
    try:
        summary = run(json.loads(Path(argv[0]).read_text()))
    except MusclefitError as exc:
        return reply_error(exc)
    return reply(summary)


if __name__ == "__main__":
    sys.exit(main())
