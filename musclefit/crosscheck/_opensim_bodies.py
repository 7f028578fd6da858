"""OpenSim 4.6 body, path-point and wrap-object poses at given postures, in a child process.

``python -m musclefit.crosscheck._opensim_bodies --model M.osim --postures P.json --out O.npz
[--muscles NAME ...] [--no-wraps]``

The reference for :class:`musclefit.model.osim_kinematics.OsimKinematics`. The child
(:func:`main`) is the only part that imports ``opensim``, which must never share a process
with CasADi; this module imports nothing of musclefit but :mod:`musclefit.errors` (no
casadi), and :func:`opensim_body_poses` is the caller's side (numpy and the standard library).

For each posture every coordinate starts at its model default; the ones given are set with
``Coordinate.setValue(state, value, enforceConstraints=False)`` (a locked or clamped
coordinate is unlocked / unclamped in that state only, so the value is used exactly); the
state is realised to Position and recorded:

* ``R[k, b]`` (3x3) and ``p[k, b]`` (3,): ``Body.getTransformInGround(state)`` of body b
  (``x_ground = R x_body + p``);
* ``points[k]``: every point of every requested muscle's PathPointSet (active or not) by
  ``AbstractPathPoint.getLocationInGround``, and ``point_active[k]`` by ``isActive``;
  names and bodies in ``point_muscle``, ``point_name``, ``point_body`` (same order every
  posture);
* ``wrap_R[k, w]``, ``wrap_p[k, w]``: the wrap object's frame in ground,
  ``getFrame().getTransformInGround(state) * WrapObject.getTransform()``;
* ``length[k, m]``: ``GeometryPath.getLength`` of each requested muscle, and its current
  path (``getCurrentPath``: active path points and wrap tangent points, in order):
  ``cpath_count[k, m]`` points, the next rows of ``cpath_points`` (ground),
  ``cpath_wrap`` (the wrap object's name for a tangent point, ``""`` for a path point) and
  ``cpath_wrap_length`` (``PathWrapPoint.getWrapLength``, the arc OpenSim adds to the
  length between the two tangent points of one wrap; 0 for path points), in row-major
  (posture, muscle) order.

Errors: a :class:`musclefit.errors.MusclefitError` is reported on stderr as one line
``MUSCLEFIT_ERROR {"kind": ..., "message": ...}`` (exit status 2), as in
:mod:`musclefit.crosscheck.opensim_ref`; :func:`opensim_body_poses` re-raises it.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from musclefit.crosscheck._child import reply, reply_error, run_child
from musclefit.errors import BackendError, ModelFileError, MotionDataError, MusclefitError

MODULE = "musclefit.crosscheck._opensim_bodies"


# ------------------------------------------------------------------------------- child side
def _import_opensim():
    if "casadi" in sys.modules:  # pragma: no cover - misuse guard
        raise BackendError(f"{MODULE} was imported into a process that imported casadi; run it as "
                           f"`python -m {MODULE}` (a subprocess)")
    try:
        import opensim
    except ImportError as exc:
        raise BackendError(f"the 'opensim' package cannot be imported ({exc}); install OpenSim 4.6") from exc
    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString("error")
    return opensim


def _mat(R) -> list[list[float]]:
    return [[R.get(i, j) for j in range(3)] for i in range(3)]


def _vec(v) -> list[float]:
    return [v.get(0), v.get(1), v.get(2)]


def compute(model_path: str, postures: list[dict[str, float]], muscles: Sequence[str] | None = None,
            wraps: bool = True) -> dict[str, np.ndarray]:
    """Body / path-point / wrap poses at the postures (runs OpenSim; child side only)."""
    osim = _import_opensim()
    path = Path(model_path)
    if not path.is_file():
        raise ModelFileError(f"model file '{path}' does not exist")
    try:
        model = osim.Model(str(path))
    except Exception as exc:  # SWIG turns OpenSim::Exception into RuntimeError
        raise ModelFileError(f"OpenSim could not read '{path}': {str(exc).strip()}") from exc
    state = model.initSystem()
    cset = model.getCoordinateSet()
    cnames = [cset.get(i).getName() for i in range(cset.getSize())]
    unknown = sorted({n for p in postures for n in p} - set(cnames))
    if unknown:
        raise ModelFileError(f"postures for '{path}': unknown coordinate(s) {', '.join(unknown)}")
    bset = model.getBodySet()
    bodies = [bset.get(i) for i in range(bset.getSize())]
    mset = model.getMuscles()
    all_mus = [mset.get(i).getName() for i in range(mset.getSize())]
    muscles = list(all_mus if muscles is None else muscles)
    bad = [m for m in muscles if m not in all_mus]
    if bad:
        raise ModelFileError(f"'{path}': unknown muscle(s) {', '.join(bad)}")
    pts = []  # (muscle, point object)
    for name in muscles:
        pps = mset.get(name).getGeometryPath().getPathPointSet()
        pts += [(name, pps.get(i)) for i in range(pps.getSize())]
    paths = [mset.get(name).getGeometryPath() for name in muscles]
    wobjs = []
    if wraps:
        for b in bodies:
            ws = b.getWrapObjectSet()
            wobjs += [ws.get(i) for i in range(ws.getSize())]
    q_default = osim.Vector(state.getQ())
    n = len(postures)
    R = np.empty((n, len(bodies), 3, 3))
    p = np.empty((n, len(bodies), 3))
    P = np.empty((n, len(pts), 3))
    act = np.zeros((n, len(pts)), dtype=bool)
    WR = np.empty((n, len(wobjs), 3, 3))
    Wp = np.empty((n, len(wobjs), 3))
    q_all = np.empty((n, len(cnames)))
    length = np.empty((n, len(muscles)))
    ccount = np.zeros((n, len(muscles)), dtype=np.int32)
    cpts, cwrap, cwlen = [], [], []
    t0 = time.perf_counter()
    for k, posture in enumerate(postures):
        state.setQ(q_default)
        for name, value in posture.items():
            c = cset.get(name)
            if c.getLocked(state):
                c.setLocked(state, False)
            if c.getClamped(state):
                c.setClamped(state, False)
            c.setValue(state, float(value), False)
        model.realizePosition(state)
        q_all[k] = [cset.get(i).getValue(state) for i in range(len(cnames))]
        for i, b in enumerate(bodies):
            T = b.getTransformInGround(state)
            R[k, i] = _mat(T.R())
            p[k, i] = _vec(T.p())
        for i, (_, pp) in enumerate(pts):
            P[k, i] = _vec(pp.getLocationInGround(state))
            act[k, i] = bool(pp.isActive(state))
        for i, w in enumerate(wobjs):
            T = w.getFrame().getTransformInGround(state).compose(w.getTransform())
            WR[k, i] = _mat(T.R())
            Wp[k, i] = _vec(T.p())
        for i, gp in enumerate(paths):
            length[k, i] = gp.getLength(state)
            cur = gp.getCurrentPath(state)
            ccount[k, i] = cur.getSize()
            for j in range(cur.getSize()):
                pt = cur.get(j)
                cpts.append(_vec(pt.getLocationInGround(state)))
                wp = osim.PathWrapPoint.safeDownCast(pt)
                cwrap.append(wp.getWrapObject().getName() if wp is not None else "")
                cwlen.append(wp.getWrapLength(state) if wp is not None else 0.0)
    return {
        "model": np.array(str(path.resolve())),
        "opensim_version": np.array(osim.GetVersion()),
        "coordinates": np.array(cnames),
        "q": q_all,
        "bodies": np.array([b.getName() for b in bodies]),
        "R": R,
        "p": p,
        "point_muscle": np.array([m for m, _ in pts], dtype=str),
        "point_name": np.array([pp.getName() for _, pp in pts], dtype=str),
        "point_body": np.array([pp.getParentFrame().getName() for _, pp in pts], dtype=str),
        "points": P,
        "point_active": act,
        "wraps": np.array([w.getName() for w in wobjs], dtype=str),
        "wrap_R": WR,
        "wrap_p": Wp,
        "muscles": np.array(muscles, dtype=str),
        "length": length,
        "cpath_count": ccount,
        "cpath_points": np.array(cpts, dtype=float).reshape(-1, 3),
        "cpath_wrap": np.array(cwrap, dtype=str),
        "cpath_wrap_length": np.array(cwlen, dtype=float),
        "wall_time_s": np.array(time.perf_counter() - t0),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--postures", required=True, help="JSON: list of {coordinate: value} (or {'postures': [...]})")
    ap.add_argument("--out", required=True, help="output .npz")
    ap.add_argument("--muscles", nargs="*", default=None, help="muscles whose path points to record (default all)")
    ap.add_argument("--no-wraps", action="store_true")
    args = ap.parse_args(argv)
    try:
        data = json.loads(Path(args.postures).read_text())
        if isinstance(data, dict):
            data = data.get("postures")
        if not isinstance(data, list) or not all(isinstance(d, dict) for d in data):
            raise MotionDataError(f"postures file '{args.postures}' must hold a list of {{coordinate: value}}")
        res = compute(args.model, data, args.muscles, wraps=not args.no_wraps)
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out, **res)
    except MusclefitError as exc:
        return reply_error(exc)
    return reply({"command": "bodies", "out": str(Path(args.out).resolve()), "n_postures": len(data),
                  "wall_time_s": round(float(res["wall_time_s"]), 4)})


# ------------------------------------------------------------------------------ caller side
def opensim_body_poses(model_path: str | os.PathLike, postures: Sequence[Mapping[str, float]],
                       muscles: Sequence[str] | None = None, wraps: bool = True,
                       timeout: float | None = None) -> dict[str, Any]:
    """Run the child on ``postures`` (list of ``{coordinate: value}``, internal units) and load its results.

    Returns the arrays of :func:`compute` (strings as lists). Importable next to casadi.
    """
    with tempfile.TemporaryDirectory(prefix="musclefit_bodies_") as tmp:
        ppath = Path(tmp) / "postures.json"
        ppath.write_text(json.dumps([{str(k): float(v) for k, v in p.items()} for p in postures]))
        out = Path(tmp) / "bodies.npz"
        cmd = [sys.executable, "-m", MODULE, "--model", str(Path(model_path).resolve()), "--postures", str(ppath),
               "--out", str(out)]
        if muscles is not None:
            cmd += ["--muscles", *muscles]
        if not wraps:
            cmd.append("--no-wraps")
        run_child(cmd, MODULE, timeout=timeout, summary=False)
        with np.load(out) as data:
            res: dict[str, Any] = {}
            for key in data.files:
                v = data[key]
                res[key] = (v.tolist() if v.ndim else str(v)) if v.dtype.kind in "US" else v
        return res


if __name__ == "__main__":
    sys.exit(main())
