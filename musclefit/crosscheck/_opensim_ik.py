"""OpenSim 4.6's InverseKinematicsTool on a landmark file, run in a child process.

``python -m musclefit.crosscheck._opensim_ik --model M.osim --trc F.trc --out DIR [--t0 T --t1 T]``

The child (:func:`main`) is the only part that imports ``opensim``, which must never share a
process with CasADi; it imports nothing of musclefit that does. It runs the tool with one
IKMarkerTask per marker of the file that the model has (weight 1 unless ``--weights``), the
model's constraints enforced (the Seth 2019 model's ScapulothoracicJoint keeps its scapula
on the thorax ellipsoid by construction; its AC PointConstraint is enforced by the IK
solver's constraint weight, infinite by default), then replays the solution to read every
requested model marker in the ground frame. It writes ``DIR/<name>_ik.npz`` and prints a JSON
summary as its last line; a musclefit error comes back as one stderr line
``MUSCLEFIT_ERROR {...}`` (the protocol of :mod:`musclefit.crosscheck.opensim_ref`).

:func:`opensim_inverse_kinematics` is the caller's side (numpy only).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from musclefit.crosscheck._child import reply, reply_error, run_child
from musclefit.errors import BackendError, ModelFileError, MotionDataError, MusclefitError

MODULE = "musclefit.crosscheck._opensim_ik"

#: Markers of the Seth 2019 model read back at the IK solution (ISB frames need EpM, which
#: the landmark files do not carry).
SETH_MARKERS = ("ij", "c7", "t8", "px", "centijc7", "centpxt8", "aa", "ts", "ai", "ac", "gu", "EpL", "EpM",
                "centelbow")


# --------------------------------------------------------------------------- caller side
def opensim_inverse_kinematics(model_path, trc_path, out_dir, *, t0: float | None = None, t1: float | None = None,
                               weights: dict | None = None, markers=SETH_MARKERS, name: str | None = None,
                               replay=None, timeout: float | None = 1800) -> dict:
    """Run OpenSim's InverseKinematicsTool in a child process and load what it computed.

    With ``replay`` (an IK ``.mot`` of the model, e.g. the shipped
    ``datasets/sources/seth2019/ik/ABD01.mot``) the tool is not run: that file's postures are
    replayed instead (``rms`` and ``max`` are then NaN; compute them from ``markers``).

    Returns
    -------
    dict
        ``time`` (n,); ``coordinates`` name -> (n,) (rad, m); ``rms``, ``max`` (n,): OpenSim's
        own per-frame marker RMS and largest error (m), from its ``_ik_marker_errors.sto``;
        ``markers`` name -> (n, 3): the model's markers in ground (m) at the solution;
        ``tracked``: the markers IK fitted; ``wall_time_s``: the tool's run (s);
        ``constraint_error``: the largest AC point-constraint violation (m) at the solution.
    """
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    name = name or Path(trc_path).stem
    cmd = [sys.executable, "-m", MODULE, "--model", str(Path(model_path).resolve()), "--trc",
           str(Path(trc_path).resolve()), "--out", str(out_dir), "--name", name, "--markers", *markers]
    if t0 is not None:
        cmd += ["--t0", repr(float(t0))]
    if t1 is not None:
        cmd += ["--t1", repr(float(t1))]
    if weights:
        cmd += ["--weights", json.dumps({str(k): float(v) for k, v in weights.items()})]
    if replay is not None:
        cmd += ["--replay", str(Path(replay).resolve())]
    summary = run_child(cmd, f"OpenSim inverse kinematics of {trc_path}", timeout=timeout)
    with np.load(summary["npz"], allow_pickle=False) as d:
        coords = [str(c) for c in d["coordinate_names"]]
        mk = [str(c) for c in d["marker_names"]]
        return dict(time=d["time"], coordinates={c: d["coordinates"][:, i] for i, c in enumerate(coords)},
                    rms=d["rms"], max=d["max"], markers={m: d["marker_positions"][:, i] for i, m in enumerate(mk)},
                    tracked=[str(c) for c in d["tracked"]], wall_time_s=float(summary["wall_time_s"]),
                    constraint_error=float(summary["constraint_error"]), summary=summary)


def side_by_side(model, trc_path, osim_path, out_dir, *, t0: float | None = None, t1: float | None = None,
                 shipped_mot=None, ik_kwargs: dict | None = None) -> dict:
    """OpenSim's IK on the Seth 2019 model and musclefit's IK on ``model``, same markers, side by side.

    The OpenSim side runs in a child process (:func:`opensim_inverse_kinematics`); its ISB
    frames are built from the OpenSim model's own markers at the solution (thorax: ij,
    centijc7, centpxt8; scapula: aa, ts, ai; humerus: gu, EpL, EpM), musclefit's from its
    fitted rotations (:func:`musclefit.kinematics.posture_values`), and the file's own ISB
    angles (:func:`musclefit.motion.trc.landmarks_to_motion`) are given as a third column.

    Returns
    -------
    dict
        ``time`` (n,); ``rms`` {"opensim", "opensim_moving", "musclefit"} (n,) m: OpenSim's
        reported RMS over all its tracked markers, OpenSim's RMS over the markers on the
        moving bones (the ones musclefit fits), musclefit's RMS; ``angles`` {source: (n, 6)
        deg}: humerothoracic plane, elevation (positive up), axial, scapulothoracic ISB YXZ
        y, x, z, for "opensim", "musclefit", "file"; ``columns``; ``opensim`` (the raw
        result); ``ik`` (musclefit's :class:`~musclefit.ik.IKResult` of those frames).
    """
    from musclefit.ik import inverse_kinematics, read_landmarks
    from musclefit.motion.euler import decompose
    from musclefit.motion.frames import humerus_frame, scapula_frame, thorax_frame_from_midpoints
    from musclefit.motion.trc import SETH2019_LANDMARKS, read_trc, read_trc_motion
    from musclefit.kinematics import posture_values

    o = opensim_inverse_kinematics(osim_path, trc_path, out_dir, t0=t0, t1=t1)
    inp = read_landmarks(model, trc_path)
    idx = np.searchsorted(inp.time, o["time"] - 1e-9)
    if np.any(np.abs(inp.time[idx] - o["time"]) > 1e-6):
        raise BackendError(f"OpenSim's IK frames of {trc_path} are not frames of the file")
    ik = inverse_kinematics(model, {k: v[idx] for k, v in inp.positions.items()}, time=inp.time[idx],
                            rows=inp.rows[idx], source=str(trc_path), **(ik_kwargs or {}))
    M = o["markers"]

    def isb(th, sc, hu):
        rel = [np.einsum("nji,njk->nik", th, b) for b in (hu, sc)]
        h = decompose("YXY", rel[0])
        h[:, 1] = -h[:, 1]
        return np.degrees(np.column_stack([h, decompose("YXZ", rel[1])]))

    def isb_of(M):
        th = thorax_frame_from_midpoints(M["ij"], M["centijc7"], M["centpxt8"]).rotation
        return isb(th, scapula_frame(M["aa"], M["ts"], M["ai"]).rotation,
                   humerus_frame(M["gu"], M["EpL"], M["EpM"]).rotation)

    pv = posture_values(model, ik.rotations)
    a_mf = np.degrees(np.column_stack([pv[:, 0:3], pv[:, 6:9]]))
    mo = read_trc_motion(trc_path)
    hf = mo.humerus[idx].copy()
    hf[:, 1] = -hf[:, 1]
    a_file = np.degrees(np.column_stack([hf, mo.scapula[idx]]))
    data = read_trc(trc_path)
    inv = {v: k for k, v in SETH2019_LANDMARKS.items()}
    moving = [inv[k] for k in ik.markers if k in inv]

    def rms_of(M, names):
        err = np.stack([np.linalg.norm(M[k] - data.positions[k][idx], axis=1) for k in names], axis=1)
        return np.sqrt(np.mean(err ** 2, axis=1))

    out = dict(time=o["time"], rms=dict(opensim=o["rms"], opensim_moving=rms_of(M, moving), musclefit=ik.rms),
               angles=dict(opensim=isb_of(M), musclefit=a_mf, file=a_file),
               columns=("humerus.plane", "humerus.elevation", "humerus.axial", "scapula.y", "scapula.x",
                        "scapula.z"), moving_markers=moving, opensim=o, ik=ik)
    if shipped_mot is not None:
        sh = opensim_inverse_kinematics(osim_path, trc_path, out_dir, replay=shipped_mot, name="shipped")
        k = np.searchsorted(sh["time"], o["time"] - 1e-9)
        if np.any(np.abs(sh["time"][np.minimum(k, len(k) - 1)] - o["time"]) > 1e-6):
            raise BackendError(f"{shipped_mot}: its times are not those of {trc_path}")
        Ms = {m: v[k] for m, v in sh["markers"].items()}
        out["rms"]["shipped"] = rms_of(Ms, o["tracked"])
        out["rms"]["shipped_moving"] = rms_of(Ms, moving)
        out["angles"]["shipped"] = isb_of(Ms)
        out["shipped"] = sh
    return out


def wrap_deg(a):
    """Angles (deg) wrapped to [-180, 180)."""
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


# --------------------------------------------------------------------------- child side
def _import_opensim():
    if "casadi" in sys.modules:  # pragma: no cover - guards against misuse
        raise BackendError(f"{MODULE} was imported into a process that imported casadi; run it as a child process")
    try:
        import opensim  # noqa: PLC0415
    except ImportError as exc:
        raise BackendError(f"the 'opensim' Python package cannot be imported ({exc}); install OpenSim 4.6 (the "
                           "'test' or 'opensim' extra of musclefit)") from exc
    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString("error")
    return opensim


def _trc_markers(path: Path) -> list[str]:
    with open(path) as fh:
        head = [next(fh) for _ in range(4)]
    return [c.strip() for c in head[3].split("\t")[2:] if c.strip()]


def _run_tool(osim, model, trc_path: Path, out: Path, name: str, t0, t1, weights: dict, tracked):
    """The InverseKinematicsTool on ``tracked`` markers (weight 1 unless given); (.mot, run time)."""
    tool = osim.InverseKinematicsTool()
    tool.setName(name)
    tool.setModel(model)
    tool.setMarkerDataFileName(str(trc_path))
    tasks = tool.getIKTaskSet()
    for m in tracked:
        task = osim.IKMarkerTask()
        task.setName(m)
        task.setApply(True)
        task.setWeight(float(weights.get(m, 1.0)))
        tasks.cloneAndAppend(task)
    if t0 is None or t1 is None:
        md = osim.MarkerData(str(trc_path))
        t0 = md.getStartFrameTime() if t0 is None else t0
        t1 = md.getLastFrameTime() if t1 is None else t1
    tool.setStartTime(float(t0))
    tool.setEndTime(float(t1))
    mot = out / f"{name}_ik.mot"
    tool.setOutputMotionFileName(str(mot))
    tool.setResultsDir(str(out))
    tool.set_report_errors(True)
    t_run = time.perf_counter()
    try:
        tool.run()
    except RuntimeError as exc:
        raise BackendError(f"OpenSim InverseKinematicsTool failed on {trc_path}: {str(exc).strip()[:2000]}") from exc
    return mot, time.perf_counter() - t_run


def run(model_path: Path, trc_path: Path, out: Path, name: str, t0, t1, weights: dict, markers,
        replay: Path | None = None) -> dict:
    from musclefit.crosscheck._sto import read_storage

    if not model_path.is_file():
        raise ModelFileError(f"model file '{model_path}' does not exist; give an OpenSim .osim model")
    if not trc_path.is_file():
        raise MotionDataError(f"marker file '{trc_path}' does not exist")
    osim = _import_opensim()
    model = osim.Model(str(model_path))
    state = model.initSystem()
    mset = model.getMarkerSet()
    names = [mset.get(i).getName() for i in range(mset.getSize())]
    in_file = _trc_markers(trc_path)
    tracked = [m for m in in_file if m in names]
    if not tracked:
        raise MotionDataError(f"{trc_path}: none of its markers ({', '.join(in_file)}) is a marker of {model_path}")
    unknown = [m for m in markers if m not in names]
    if unknown:
        raise ModelFileError(f"{model_path}: no marker(s) {', '.join(unknown)}")
    wall = float("nan")
    if replay is None:
        mot, wall = _run_tool(osim, model, trc_path, out, name, t0, t1, weights, tracked)
    else:
        if not replay.is_file():
            raise MotionDataError(f"motion file '{replay}' does not exist")
        mot = replay
    labels, data, header = read_storage(mot)
    deg = str(header.get("inDegrees", "no")).strip().lower() == "yes"
    t = data[:, labels.index("time")]
    cset = model.getCoordinateSet()
    cnames = [c for c in labels if c != "time"]
    q = np.empty((len(t), len(cnames)))
    pos = np.empty((len(t), len(markers), 3))
    cons = model.getConstraintSet()
    worst = 0.0
    for i in range(len(t)):
        for j, c in enumerate(cnames):
            co = cset.get(c)
            v = data[i, labels.index(c)]
            if deg and co.getMotionType() == osim.Coordinate.Rotational:
                v = math.radians(v)
            q[i, j] = v
            co.setValue(state, v, False)
        model.realizePosition(state)
        for k, m in enumerate(markers):
            p = mset.get(m).getLocationInGround(state)
            pos[i, k] = (p.get(0), p.get(1), p.get(2))
        for c in range(cons.getSize()):
            pc = osim.PointConstraint.safeDownCast(cons.get(c))
            if pc is None or not pc.get_isEnforced():
                continue
            b1 = osim.PhysicalFrame.safeDownCast(pc.getSocket("body_1").getConnecteeAsObject())
            b2 = osim.PhysicalFrame.safeDownCast(pc.getSocket("body_2").getConnecteeAsObject())
            a = b1.findStationLocationInGround(state, pc.get_location_body_1())
            b = b2.findStationLocationInGround(state, pc.get_location_body_2())
            worst = max(worst, math.dist([a.get(0), a.get(1), a.get(2)], [b.get(0), b.get(1), b.get(2)]))
    if replay is None:
        el, ed, _ = read_storage(out / f"{name}_ik_marker_errors.sto")
        rms = ed[:, el.index("marker_error_RMS")]
        mx = ed[:, el.index("marker_error_max")]
    else:
        rms = mx = np.full(len(t), np.nan)
    npz = out / f"{name}_ik.npz"
    np.savez(npz, time=t, coordinate_names=np.array(cnames), coordinates=q, rms=rms, max=mx,
             marker_names=np.array(list(markers)), marker_positions=pos, tracked=np.array(tracked))
    return dict(npz=str(npz), mot=str(mot), frames=int(len(t)), tracked=tracked, wall_time_s=wall,
                frames_per_s=len(t) / wall if wall > 0 else None, constraint_error=worst, replay=replay is not None,
                opensim_version=getattr(osim, "__version__", None))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True)
    p.add_argument("--trc", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--name", default=None)
    p.add_argument("--t0", type=float, default=None)
    p.add_argument("--t1", type=float, default=None)
    p.add_argument("--weights", default=None, help="JSON object marker -> weight (default 1)")
    p.add_argument("--markers", nargs="+", default=list(SETH_MARKERS))
    p.add_argument("--replay", default=None, help="replay this IK .mot instead of running the tool")
    a = p.parse_args(argv)
    try:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        summary = run(Path(a.model), Path(a.trc), out, a.name or Path(a.trc).stem, a.t0, a.t1,
                      json.loads(a.weights) if a.weights else {}, a.markers,
                      Path(a.replay) if a.replay else None)
    except MusclefitError as exc:
        return reply_error(exc)
    return reply(summary)


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
