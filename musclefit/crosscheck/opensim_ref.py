"""OpenSim reference computations, run as a separate process.

``python -m musclefit.crosscheck.opensim_ref <command> ...``

OpenSim 4.6 bundles its own libcasadi, so ``opensim`` and ``casadi`` cannot be imported
into the same Python process. This module is the only place in musclefit that imports
``opensim``; it never imports casadi (nor any musclefit module that does) and exchanges
data with the caller through JSON and NPZ files. The caller-side helpers live in
:mod:`musclefit.crosscheck`.

Commands
--------
``geometry``
    Muscle-tendon path lengths :math:`L_m(q)` and moment arms
    :math:`r_{mj}(q) = -\\partial L_m / \\partial q_j` (OpenSim's ``computeMomentArm``
    sign convention: a positive moment arm means the path *shortens* when the coordinate
    increases, so a positive tension produces a positive generalized force
    :math:`\\tau_j = r_{mj} F_m`), plus the path points in ground, at given postures.
``random-postures``
    Postures drawn uniformly inside the coordinate ranges stored in the model (seeded).
``static-opt``
    OpenSim's own StaticOptimization (AnalyzeTool) over an inverse-kinematics file,
    followed by a JointReaction pass that replays the optimised actuator forces, giving
    the glenohumeral reaction force per frame.

Errors
------
A :class:`musclefit.errors.MusclefitError` raised here is reported on stderr as one
line ``MUSCLEFIT_ERROR {"kind": ..., "message": ...}`` and the process exits with
status 2; :func:`musclefit.crosscheck.run_opensim_command` turns that line back into
the same exception class in the calling process.

Units: SI inside (m, rad, N, N m, s). Postures are given in each coordinate's internal
unit (rad for rotations, m for translations). IK ``.mot`` files may be in degrees; the
AnalyzeTool converts them itself when the header says ``inDegrees=yes``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

from musclefit.crosscheck._child import reply, reply_error
from musclefit.crosscheck._sto import read_storage
from musclefit.errors import (
    BackendError,
    ModelFileError,
    MotionDataError,
    MusclefitError,
    ProblemError,
)

#: Decimal places kept for posture values written by ``random-postures`` (1e-6 rad is
#: 6e-5 deg, far below any posture difference that matters, and keeps the file diffable).
POSTURE_DECIMALS = 6


# ---------------------------------------------------------------------------------------
# OpenSim import and model loading
# ---------------------------------------------------------------------------------------
def _import_opensim(log_level: str = "error"):
    """Import opensim quietly.

    OpenSim may write ``opensim.log`` into the current directory and prints a
    warning per missing ``.vtp`` geometry file; neither is useful to a caller that reads
    result files, so the file sink is removed and the console level raised.
    """
    if "casadi" in sys.modules:  # pragma: no cover - guards against misuse
        raise BackendError(
            "musclefit.crosscheck.opensim_ref was imported into a process that already "
            "imported casadi; OpenSim and CasADi cannot share a process. Run it as "
            "`python -m musclefit.crosscheck.opensim_ref ...` (a subprocess)."
        )
    try:
        import opensim  # noqa: PLC0415 - imported lazily on purpose
    except ImportError as exc:
        raise BackendError(
            f"the 'opensim' Python package cannot be imported ({exc}); install OpenSim "
            "4.6 (the 'opensim' extra of musclefit) to run the OpenSim cross-checks."
        ) from exc
    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString(log_level)
    return opensim


def _check_model_path(model_path: str | os.PathLike) -> Path:
    path = Path(model_path)
    if not path.is_file():
        raise ModelFileError(
            f"model file '{path}' does not exist (or is not a file); give the path to an "
            "OpenSim .osim model."
        )
    if path.suffix.lower() != ".osim":
        raise ModelFileError(
            f"model file '{path}' does not end in .osim; give an OpenSim model file."
        )
    return path


def _load_model(osim, model_path: str | os.PathLike):
    """Load an .osim model; missing display geometry (.vtp) only produces warnings."""
    path = _check_model_path(model_path)
    try:
        model = osim.Model(str(path))
    except Exception as exc:  # SWIG turns OpenSim::Exception into RuntimeError
        raise ModelFileError(
            f"OpenSim could not read model file '{path}': {str(exc).strip()}. Check that "
            "it is an OpenSim 4 .osim XML file."
        ) from exc
    return model, path


# ---------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------
def read_postures(path: str | os.PathLike) -> list[dict[str, float]]:
    """Read postures from JSON.

    Accepted layouts: a list of ``{coordinate: value}`` dicts, or a dict with key
    ``"postures"`` holding such a list (the layout ``random-postures`` writes). Values are
    in the coordinate's internal unit (rad or m).
    """
    path = Path(path)
    if not path.is_file():
        raise MotionDataError(f"postures file '{path}' does not exist.")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise MotionDataError(
            f"postures file '{path}' is not valid JSON ({exc}); write a list of "
            "{coordinate: value} objects."
        ) from exc
    if isinstance(data, dict):
        if "postures" not in data:
            raise MotionDataError(
                f"postures file '{path}': a JSON object must have a 'postures' key "
                "holding a list of {coordinate: value} objects."
            )
        data = data["postures"]
    if not isinstance(data, list) or not data:
        raise MotionDataError(
            f"postures file '{path}' must hold a non-empty list of {{coordinate: value}} "
            "objects."
        )
    postures = []
    for i, item in enumerate(data):
        if not isinstance(item, dict):
            raise MotionDataError(
                f"postures file '{path}', posture {i}: expected an object "
                f"{{coordinate: value}}, got {type(item).__name__}."
            )
        posture = {}
        for name, value in item.items():
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise MotionDataError(
                    f"postures file '{path}', posture {i}, coordinate '{name}': value "
                    f"{value!r} is not a number."
                ) from None
            if not math.isfinite(value):
                raise MotionDataError(
                    f"postures file '{path}', posture {i}, coordinate '{name}': value "
                    f"{value} is not finite."
                )
            posture[str(name)] = value
        postures.append(posture)
    return postures


def _names(osim_set) -> list[str]:
    return [osim_set.get(i).getName() for i in range(osim_set.getSize())]


def _unknown(kind: str, wanted, known, where: str) -> None:
    missing = [n for n in wanted if n not in set(known)]
    if missing:
        import difflib  # noqa: PLC0415

        hints = []
        for n in missing[:5]:
            close = difflib.get_close_matches(n, known, n=3)
            hints.append(f"'{n}'" + (f" (did you mean {', '.join(close)}?)" if close else ""))
        raise ModelFileError(
            f"{where}: unknown {kind} {', '.join(hints)}"
            + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            + f"; the model has {len(known)} {kind}s."
        )


def compute_geometry(
    model_path,
    postures: list[dict[str, float]],
    muscles: list[str] | None = None,
    moment_arm_coords: list[str] | None = None,
    with_path_points: bool = True,
    assemble: bool = False,
    fd_step: float = 0.0,
    log_level: str = "error",
) -> dict[str, np.ndarray]:
    r"""Path lengths and moment arms of muscles at postures, computed by OpenSim.

    For posture :math:`k`, every coordinate starts at its model default; the
    coordinates named in the posture are then set (a locked or clamped coordinate is
    unlocked / unclamped in that state only, so the requested value is used exactly), and
    the state is realised to Position. Recorded per muscle :math:`m`:

    * ``length[k, m]`` = :math:`L_m(q_k)`, the geometry-path length (m);
    * ``moment_arm[k, m, j]`` = :math:`r_{mj}(q_k) = -\partial L_m/\partial q_j` (m for
      rotational coordinates, dimensionless for translational ones), by
      ``Muscle.computeMomentArm``;
    * the current path points (fixed, via and wrap-tangent points) in ground.

    Parameters
    ----------
    assemble : bool
        If true, ``Model.assemble`` is called after setting the values, so kinematic
        constraints are satisfied (this may move coordinates that were given). Off by
        default: a cross-check wants exactly the requested coordinates.
    fd_step : float
        If positive, also return ``moment_arm_fd[k, m, j]`` =
        :math:`-(L_m(q_k + h e_j) - L_m(q_k - h e_j)) / 2h` with :math:`h` = ``fd_step``
        (central differences of OpenSim's own lengths, no assembly). For paths over
        WrapCylinder / WrapEllipsoid objects OpenSim's ``computeMomentArm`` differs from
        this by up to ~1 cm in das4_v4 (see the tests); the difference quotient is the
        reference for a model whose moment arms are exact derivatives of its lengths.

    Returns
    -------
    dict of numpy arrays, written as-is to the ``.npz`` file (see ``cmd_geometry``).
    """
    osim = _import_opensim(log_level)
    model, path = _load_model(osim, model_path)
    state = model.initSystem()
    coord_set = model.getCoordinateSet()
    coord_names = _names(coord_set)
    muscle_set = model.getMuscles()
    muscle_names_all = _names(muscle_set)

    given = sorted({name for p in postures for name in p})
    _unknown("coordinate", given, coord_names, f"postures for model '{path}'")
    muscles = list(muscles) if muscles else muscle_names_all
    _unknown("muscle", muscles, muscle_names_all, f"muscle list for model '{path}'")
    if moment_arm_coords is None:
        moment_arm_coords = [c for c in coord_names if c in set(given)]
    moment_arm_coords = list(moment_arm_coords)
    _unknown("coordinate", moment_arm_coords, coord_names,
             f"moment-arm coordinates for model '{path}'")

    coords = {name: coord_set.get(name) for name in coord_names}
    mus = [muscle_set.get(name) for name in muscles]
    ma_coords = [coords[name] for name in moment_arm_coords]
    q_default = osim.Vector(state.getQ())
    n_post, n_mus, n_ma = len(postures), len(mus), len(ma_coords)

    length = np.empty((n_post, n_mus))
    moment_arm = np.empty((n_post, n_mus, n_ma))
    moment_arm_fd = np.empty((n_post, n_mus, n_ma)) if fd_step > 0 else None
    q_all = np.empty((n_post, len(coord_names)))
    out_of_range = np.zeros((n_post, len(coord_names)), dtype=bool)
    pts, pt_body, pt_count = [], [], np.zeros((n_post, n_mus), dtype=np.int32)

    t_start = time.perf_counter()
    for k, posture in enumerate(postures):
        state.setQ(q_default)
        for name, value in posture.items():
            c = coords[name]
            if c.getLocked(state):
                c.setLocked(state, False)
            if c.getClamped(state):
                c.setClamped(state, False)
            c.setValue(state, value, False)
        if assemble:
            model.assemble(state)
        model.realizePosition(state)
        for j, name in enumerate(coord_names):
            c = coords[name]
            q_all[k, j] = c.getValue(state)
            out_of_range[k, j] = not (c.getRangeMin() <= q_all[k, j] <= c.getRangeMax())
        for m, muscle in enumerate(mus):
            length[k, m] = muscle.getLength(state)
            for j, c in enumerate(ma_coords):
                moment_arm[k, m, j] = muscle.computeMomentArm(state, c)
            if with_path_points:
                # getCurrentPath is computed at Position stage; nothing moved since.
                current = muscle.getGeometryPath().getCurrentPath(state)
                pt_count[k, m] = current.getSize()
                for i in range(current.getSize()):
                    point = current.get(i)
                    loc = point.getLocationInGround(state)
                    pts.append((loc.get(0), loc.get(1), loc.get(2)))
                    pt_body.append(point.getParentFrame().getName())
        if moment_arm_fd is not None:
            for j, c in enumerate(ma_coords):
                value = c.getValue(state)
                c.setLocked(state, False)
                c.setClamped(state, False)
                sides = []
                for step in (fd_step, -fd_step):
                    c.setValue(state, value + step, False)
                    model.realizePosition(state)
                    sides.append([muscle.getLength(state) for muscle in mus])
                c.setValue(state, value, False)
                moment_arm_fd[k, :, j] = -(np.array(sides[0]) - np.array(sides[1])) / (
                    2.0 * fd_step)
            model.realizePosition(state)
    wall = time.perf_counter() - t_start

    return {
        "model": np.array(str(path.resolve())),
        "opensim_version": np.array(osim.GetVersion()),
        "muscles": np.array(muscles),
        "coordinates": np.array(coord_names),
        "moment_arm_coords": np.array(moment_arm_coords),
        "q": q_all,
        "out_of_range": out_of_range,
        "length": length,
        "moment_arm": moment_arm,
        "path_points": np.array(pts, dtype=float).reshape(-1, 3),
        "path_point_body": np.array(pt_body, dtype=str),
        "path_point_count": pt_count,
        "wall_time_s": np.array(wall),
        **({"moment_arm_fd": moment_arm_fd, "fd_step": np.array(fd_step)}
           if moment_arm_fd is not None else {}),
    }


def cmd_geometry(args) -> dict:
    postures = read_postures(args.postures)
    result = compute_geometry(
        args.model,
        postures,
        muscles=args.muscles,
        moment_arm_coords=args.moment_arm_coords,
        with_path_points=not args.no_path_points,
        assemble=args.assemble,
        fd_step=args.fd_step,
        log_level=args.log_level,
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **result)
    n_post, n_mus = result["length"].shape
    return {
        "command": "geometry",
        "out": str(out.resolve()),
        "n_postures": n_post,
        "n_muscles": n_mus,
        "n_moment_arm_coords": int(result["moment_arm"].shape[2]),
        "wall_time_s": round(float(result["wall_time_s"]), 4),
        "n_out_of_range": int(result["out_of_range"].sum()),
    }


# ---------------------------------------------------------------------------------------
# random-postures
# ---------------------------------------------------------------------------------------
def random_postures(model_path, coords: list[str], n: int, seed: int,
                    margin: float = 0.0, log_level: str = "error") -> dict:
    r"""Draw ``n`` postures uniformly in the model's coordinate ranges.

    :math:`q_j \sim U(a_j + \mu w_j,\; b_j - \mu w_j)` with range :math:`[a_j, b_j]`,
    width :math:`w_j = b_j - a_j` and margin fraction :math:`\mu \in [0, 0.5)`, drawn by
    ``numpy.random.default_rng(seed)`` coordinate by coordinate within a posture, and
    rounded to ``POSTURE_DECIMALS`` decimals.
    """
    if n < 1:
        raise ProblemError(f"random-postures: --n must be at least 1 (got {n}).")
    if not 0.0 <= margin < 0.5:
        raise ProblemError(f"random-postures: --margin must be in [0, 0.5) (got {margin}).")
    osim = _import_opensim(log_level)
    model, path = _load_model(osim, model_path)
    coord_set = model.getCoordinateSet()
    _unknown("coordinate", coords, _names(coord_set), f"coordinate list for model '{path}'")
    ranges = {}
    for name in coords:
        c = coord_set.get(name)
        lo, hi = c.getRangeMin(), c.getRangeMax()
        w = hi - lo
        ranges[name] = (lo + margin * w, hi - margin * w)
    rng = np.random.default_rng(seed)
    lo = np.array([ranges[c][0] for c in coords])
    hi = np.array([ranges[c][1] for c in coords])
    draws = np.round(rng.uniform(lo, hi, size=(n, len(coords))), POSTURE_DECIMALS)
    # Rounding may step just outside a range end; clip back inside.
    draws = np.clip(draws, lo, hi)
    return {
        "model": str(path.resolve()),
        "seed": seed,
        "margin": margin,
        "unit": "coordinate internal unit (rad for rotations, m for translations)",
        "coordinates": list(coords),
        "ranges": {c: [round(ranges[c][0], 9), round(ranges[c][1], 9)] for c in coords},
        "postures": [
            {c: float(v) for c, v in zip(coords, row)} for row in draws
        ],
    }


def _postures_json(result: dict) -> str:
    """JSON with one posture per line, so that posture files diff line by line."""
    head = {k: v for k, v in result.items() if k != "postures"}
    lines = json.dumps(head, indent=1)[:-2].splitlines()
    body = ",\n".join("  " + json.dumps(p) for p in result["postures"])
    return "\n".join(lines) + ',\n "postures": [\n' + body + "\n ]\n}\n"


def cmd_random_postures(args) -> dict:
    result = random_postures(args.model, args.coords, args.n, args.seed, args.margin,
                             args.log_level)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_postures_json(result))
    return {"command": "random-postures", "out": str(out.resolve()),
            "n_postures": len(result["postures"]), "coordinates": result["coordinates"]}


# ---------------------------------------------------------------------------------------
# static-opt
# ---------------------------------------------------------------------------------------
def _add_reserves(osim, model, mode: str, optimal_force: float) -> list[dict]:
    """Adjust the model's CoordinateActuators (reserves) according to ``mode``.

    ``model``: keep the model's own actuators unchanged;
    ``add``: add a CoordinateActuator ``<coord>_reserve`` (optimal force
    ``optimal_force``, unbounded control) on every coordinate that has none;
    ``replace``: remove the model's CoordinateActuators, then ``add``;
    ``none``: remove all CoordinateActuators (muscles only).
    Returns the list of CoordinateActuators in the model afterwards.
    """
    force_set = model.updForceSet()
    if mode in ("replace", "none"):
        for i in reversed(range(force_set.getSize())):
            if force_set.get(i).getConcreteClassName() == "CoordinateActuator":
                force_set.remove(i)
    if mode in ("add", "replace"):
        if not optimal_force > 0:
            raise ProblemError(
                f"static-opt: --reserve-force must be positive (got {optimal_force})."
            )
        covered = set()
        for i in range(force_set.getSize()):
            f = force_set.get(i)
            if f.getConcreteClassName() == "CoordinateActuator":
                covered.add(osim.CoordinateActuator.safeDownCast(f).get_coordinate())
        coord_set = model.getCoordinateSet()
        for i in range(coord_set.getSize()):
            c = coord_set.get(i)
            if c.getName() in covered or c.getDefaultLocked():
                continue
            act = osim.CoordinateActuator(c.getName())
            act.setName(f"{c.getName()}_reserve")
            act.setOptimalForce(optimal_force)
            act.setMinControl(-math.inf)
            act.setMaxControl(math.inf)
            model.addForce(act)
    elif mode not in ("model", "none"):
        raise ProblemError(
            f"static-opt: unknown --reserves mode '{mode}'; use model, add, replace or none."
        )
    reserves = []
    for i in range(force_set.getSize()):
        f = force_set.get(i)
        if f.getConcreteClassName() == "CoordinateActuator":
            ca = osim.CoordinateActuator.safeDownCast(f)
            reserves.append({"name": ca.getName(), "coordinate": ca.get_coordinate(),
                             "optimal_force": ca.getOptimalForce()})
    return reserves


_NUM = r"([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?|nan|-?inf)"
_FAIL_RE = re.compile(r"could not find a solution at time\s*=\s*" + _NUM)
_STAMP = r"^\[(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d+)\]"
_PERF_RE = re.compile(_STAMP + r".*time = " + _NUM + r" Performance = " + _NUM
                      + r" Constraint violation = " + _NUM, re.M)
_EXEC_RE = re.compile(_STAMP + r".*Executing the analyses", re.M)


def _stamp_seconds(stamp: str) -> float:
    from datetime import datetime  # noqa: PLC0415

    return datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S.%f").timestamp()


def parse_static_opt_log(text: str) -> dict:
    """Per-frame records of OpenSim's StaticOptimization log (info level).

    Each solved frame logs ``time = t Performance = J Constraint violation = c`` with a
    millisecond time stamp; ``J`` is the objective :math:`\\sum a^p` and ``c`` the norm
    of the acceleration-constraint residual :math:`\\ddot q(a) - \\ddot q_{IK}`. The
    wall time of a frame is the gap between its stamp and the previous one (the first
    frame counts from "Executing the analyses", so it includes the cold start).
    """
    frames = _PERF_RE.findall(text)
    start = _EXEC_RE.findall(text)
    stamps = [_stamp_seconds(f[0]) for f in frames]
    t_prev = [_stamp_seconds(start[-1])] if start else stamps[:1]
    gaps = np.diff(np.array(t_prev + stamps)) if stamps else np.array([])
    failed = [float(m.group(1)) for m in _FAIL_RE.finditer(text)]
    return {
        "time": [float(f[1]) for f in frames],
        "performance": [float(f[2]) for f in frames],
        "constraint_violation": [float(f[3]) for f in frames],
        "frame_wall_s": gaps.tolist(),
        "failed_times": failed,
    }


class _StdoutToFile:
    """Send file descriptor 1 to a file while OpenSim runs.

    OpenSim's console logger writes to the process stdout; the CLI keeps its stdout for
    the one-line JSON summary. Everything OpenSim says is also in the log file sink.
    """

    def __init__(self, path: Path):
        self.path = path

    def __enter__(self):
        sys.stdout.flush()
        self._saved = os.dup(1)
        self._file = open(self.path, "ab")  # noqa: SIM115 - closed in __exit__
        os.dup2(self._file.fileno(), 1)
        return self

    def __exit__(self, *exc):
        sys.stdout.flush()
        os.dup2(self._saved, 1)
        os.close(self._saved)
        self._file.close()
        return False


def _run_tool(tool, what: str, log_path: Path) -> None:
    try:
        tool.run()
    except RuntimeError as exc:  # OpenSim::Exception through SWIG
        raise BackendError(
            f"OpenSim {what} (AnalyzeTool) failed: {str(exc).strip()[:2000]}. See the "
            f"log '{log_path}'."
        ) from exc


def static_optimization(
    model_path,
    ik_path,
    out_dir,
    frames: int | None = None,
    first_frame: int = 0,
    t0: float | None = None,
    t1: float | None = None,
    reserves: str = "model",
    reserve_force: float = 1.0,
    disable_constraints: list[str] | None = None,
    lowpass_hz: float = 6.0,
    activation_exponent: float = 2.0,
    use_muscle_physiology: bool = True,
    convergence: float = 1e-4,
    max_iterations: int = 100,
    joint_reaction: str | None = "GlenoHumeral",
    jr_on: str = "child",
    jr_frame: str = "parent",
    name: str | None = None,
    log_level: str = "info",
    speeds: str | os.PathLike | None = None,
) -> dict:
    r"""Run OpenSim's StaticOptimization (and a JointReaction pass) on an IK file.

    StaticOptimization solves, per frame, the OpenSim problem

    .. math::

        \min_a \sum_i a_i^{p} \quad\text{s.t.}\quad
        \ddot q_j(a; q, \dot q) = \ddot q_{IK,j},\;
        u^{min}_i \le a_i \le u^{max}_i,

    for every coordinate :math:`j` that is neither locked nor the dependent coordinate
    of a coupler constraint (OpenSim's rule; a PointConstraint such as the Seth model's
    AC removes no coordinate from this list, which over-constrains the problem unless
    the splined IK accelerations satisfy it exactly), with :math:`u^{min}, u^{max}` each
    actuator's min/max control (0.01 and 1 for the Seth muscles, unbounded for its
    CoordinateActuators), :math:`p` = ``activation_exponent``, muscle force
    :math:`F = a\,F_{max} f_L f_V \cos\alpha` when ``use_muscle_physiology`` (rigid
    tendon) and reserve/residual actuator force :math:`\tau = a\,F_{opt}` (unbounded
    :math:`a`, so a reserve of optimal force :math:`F_{opt}` costs
    :math:`(\tau/F_{opt})^2`). :math:`q, \dot q, \ddot q` come from the IK file, splined
    by the AnalyzeTool after an optional low-pass filter (``lowpass_hz``; <= 0 for
    none).

    The JointReaction pass replays the optimised actuator forces (``forces_file``) and
    reports the reaction load of ``joint_reaction`` acting on its ``jr_on`` body
    ("child" = humerus for GlenoHumeral), expressed in frame ``jr_frame`` ("parent" =
    the joint's parent body, the scapula; "child"; "ground"; or a component path).

    ``speeds``: a file of generalized speeds :math:`u` (the AnalyzeTool's
    ``speeds_file``: columns named by the speed state variables, e.g.
    ``/jointset/GlenoHumeral/plane_elv/speed``, at exactly the times of the IK file) used
    instead of the AnalyzeTool's own :math:`u = d q / dt` (the derivative of a quintic
    GCV spline of the coordinates). The target accelerations are then the spline
    derivatives of these speeds. Needed where a mobilizer's speeds are not the time
    derivatives of its coordinates (the Seth model's ScapulothoracicJoint) and to pose a
    quasi-static problem (speeds all zero, so :math:`u = 0` and :math:`\dot u = 0`). It
    requires ``lowpass_hz <= 0``: OpenSim pads, resamples and filters only the
    coordinates, after which the speeds no longer line up with them.

    The frame window is either ``frames`` rows starting at row ``first_frame`` of the IK
    file or the time interval ``[t0, t1]``. Writes into ``out_dir``: the model actually
    run (``<name>_model.osim``), the setup XML files, OpenSim's result tables, the
    OpenSim log, and ``<name>_summary.json`` (also returned).
    """
    out_dir = Path(out_dir).resolve()
    model_path = _check_model_path(model_path)
    labels, data, header = read_storage(ik_path)
    ik_path = Path(ik_path).resolve()
    if "time" not in labels:
        raise MotionDataError(f"motion file '{ik_path}' has no 'time' column.")
    times = data[:, labels.index("time")]
    if np.any(np.diff(times) <= 0):
        r = int(np.argmax(np.diff(times) <= 0)) + 1
        raise MotionDataError(
            f"motion file '{ik_path}', data row {r}: time {times[r]} does not increase."
        )
    if frames is not None:
        if frames < 1 or first_frame < 0 or first_frame + frames > len(times):
            raise ProblemError(
                f"static-opt: frames {first_frame}..{first_frame + frames - 1} are outside "
                f"the {len(times)} rows of '{ik_path}'."
            )
        t0, t1 = float(times[first_frame]), float(times[first_frame + frames - 1])
    else:
        t0 = float(times[0]) if t0 is None else float(t0)
        t1 = float(times[-1]) if t1 is None else float(t1)
        if not times[0] <= t0 <= t1 <= times[-1]:
            raise ProblemError(
                f"static-opt: time window [{t0}, {t1}] is outside the times "
                f"[{times[0]}, {times[-1]}] of '{ik_path}'."
            )
    name = name or ik_path.stem
    if speeds is not None:
        speeds = Path(speeds).resolve()
        if not speeds.is_file():
            raise MotionDataError(f"speeds file '{speeds}' does not exist.")
        if lowpass_hz > 0:
            raise ProblemError(
                "static-opt: --speeds needs --lowpass 0 (OpenSim pads, resamples and "
                "filters the coordinates only, so a speeds file would no longer match "
                "their times); filter the coordinates before writing both files."
            )
    out_dir.mkdir(parents=True, exist_ok=True)

    osim = _import_opensim(log_level)
    log_path = out_dir / f"{name}_opensim.log"
    if log_path.exists():
        log_path.unlink()
    osim.Logger.addFileSink(str(log_path))

    t_setup = time.perf_counter()
    model, _ = _load_model(osim, model_path)
    coord_names = _names(model.getCoordinateSet())
    missing = [c for c in coord_names if c not in labels]
    if missing:
        raise MotionDataError(
            f"motion file '{ik_path}' has no column for model coordinate(s) "
            f"{', '.join(missing)} of '{model_path}'; give an IK file of this model."
        )
    disabled = []
    for cname in disable_constraints or []:
        cset = model.updConstraintSet()
        if cset.getIndex(cname) < 0:
            _unknown("constraint", [cname], _names(cset), f"model '{model_path}'")
        cset.get(cname).set_isEnforced(False)
        disabled.append(cname)
    reserve_list = _add_reserves(osim, model, reserves, reserve_force)
    model.finalizeConnections()
    run_model = out_dir / f"{name}_model.osim"
    model.printToXML(str(run_model))

    def make_tool(tool_name: str):
        tool = osim.AnalyzeTool()
        tool.setName(tool_name)
        tool.setModelFilename(str(run_model))
        tool.setCoordinatesFileName(str(ik_path))
        if speeds is not None:
            tool.setSpeedsFileName(str(speeds))
        tool.setLowpassCutoffFrequency(lowpass_hz if lowpass_hz > 0 else -1.0)
        tool.setInitialTime(t0)
        tool.setFinalTime(t1)
        tool.setResultsDir(str(out_dir))
        return tool

    so = osim.StaticOptimization()
    so.setName("StaticOptimization")
    so.setStartTime(t0)
    so.setEndTime(t1)
    so.setUseModelForceSet(True)
    so.setActivationExponent(activation_exponent)
    so.setUseMusclePhysiology(use_muscle_physiology)
    so.setConvergenceCriterion(convergence)
    so.setMaxIterations(max_iterations)
    tool = make_tool(name)
    tool.getAnalysisSet().cloneAndAppend(so)
    setup_so = out_dir / f"{name}_setup_StaticOptimization.xml"
    tool.printToXML(str(setup_so))
    # Reload from the setup file: an AnalyzeTool built in memory does not load its
    # coordinates into states ("a storage object containing the time histories of
    # states was not specified"); the file constructor does all of that.
    tool = osim.AnalyzeTool(str(setup_so))
    setup_time = time.perf_counter() - t_setup

    t_run = time.perf_counter()
    _run_tool(tool, "StaticOptimization", log_path)
    so_wall = time.perf_counter() - t_run

    forces_table = out_dir / f"{name}_StaticOptimization_force.sto"
    act_table = out_dir / f"{name}_StaticOptimization_activation.sto"
    if not forces_table.is_file():
        raise BackendError(
            f"OpenSim StaticOptimization wrote no force table '{forces_table}'; see the "
            f"log '{log_path}'."
        )
    f_labels, f_data, _ = read_storage(forces_table)
    n_frames = f_data.shape[0]
    log = parse_static_opt_log(log_path.read_text())
    failed = log["failed_times"]
    steady = log["frame_wall_s"][1:]

    muscle_names = _names(model.getMuscles())
    reserve_names = [r["name"] for r in reserve_list]
    max_reserve = {
        r: round(float(np.max(np.abs(f_data[:, f_labels.index(r)]))), 6)
        for r in reserve_names if r in f_labels
    }
    muscle_cols = [f_labels.index(m) for m in muscle_names if m in f_labels]

    summary = {
        "command": "static-opt",
        "opensim_version": osim.GetVersion(),
        "model": str(model_path.resolve()),
        "model_run": str(run_model),
        "ik": str(ik_path),
        "ik_in_degrees": header.get("inDegrees", "no").lower() == "yes",
        "speeds_file": None if speeds is None else str(speeds),
        "out_dir": str(out_dir),
        "t0": t0,
        "t1": t1,
        "n_frames": int(n_frames),
        "setup_time_s": round(setup_time, 4),
        "wall_time_s": round(so_wall, 4),
        "time_per_frame_s": round(so_wall / max(n_frames, 1), 5),
        "analysis_time_s": round(float(np.sum(log["frame_wall_s"])), 4),
        "first_frame_s": round(log["frame_wall_s"][0], 4) if log["frame_wall_s"] else None,
        "time_per_frame_steady_s": round(float(np.median(steady)), 5) if steady else None,
        "frame_times": [round(t, 6) for t in log["time"]],
        "frame_wall_s": [round(t, 4) for t in log["frame_wall_s"]],
        "performance": log["performance"],
        "constraint_violation": log["constraint_violation"],
        "forces_table": str(forces_table),
        "activations_table": str(act_table),
        "setup_file": str(setup_so),
        "log": str(log_path),
        "n_muscles": len(muscle_cols),
        "reserves_mode": reserves,
        "reserves": reserve_list,
        "max_abs_reserve": max_reserve,
        "disabled_constraints": disabled,
        "lowpass_hz": lowpass_hz if lowpass_hz > 0 else None,
        "activation_exponent": activation_exponent,
        "use_muscle_physiology": use_muscle_physiology,
        "convergence": convergence,
        "max_iterations": max_iterations,
        "failed_frame_times": [round(t, 6) for t in failed],
        "n_failed_frames": len(failed),
        "muscle_force_sum_N": [round(float(v), 4) for v in f_data[:, muscle_cols].sum(axis=1)],
        "joint_reaction": None,
    }

    if joint_reaction:
        summary["joint_reaction"] = _joint_reaction_pass(
            osim, model, make_tool, name, out_dir, forces_table, joint_reaction, jr_on,
            jr_frame, t0, t1, n_frames,
        )
    summary_path = out_dir / f"{name}_summary.json"
    summary["summary"] = str(summary_path)
    summary_path.write_text(json.dumps(summary, indent=1) + "\n")
    osim.Logger.removeFileSink()
    return summary


def _joint_reaction_pass(osim, model, make_tool, name, out_dir, forces_table, joint,
                         on_body, frame, t0, t1, n_frames) -> dict:
    joint_set = model.getJointSet()
    if joint_set.getIndex(joint) < 0:
        _unknown("joint", [joint], _names(joint_set), "joint reaction")
    j = joint_set.get(joint)
    frames = {
        "parent": j.getParentFrame().findBaseFrame(),
        "child": j.getChildFrame().findBaseFrame(),
    }
    if frame in frames:
        frame_path = frames[frame].getAbsolutePathString()
    elif frame == "ground":
        frame_path = "/ground"
    else:
        frame_path = frame
    jr = osim.JointReaction()
    jr.setName("JointReaction")
    jr.setStartTime(t0)
    jr.setEndTime(t1)
    jr.setForcesFileName(str(forces_table))
    names = osim.ArrayStr()
    names.append(joint)
    jr.setJointNames(names)
    on = osim.ArrayStr()
    on.append(on_body)
    jr.setOnBody(on)
    in_frame = osim.ArrayStr()
    in_frame.append(frame_path)
    jr.setInFrame(in_frame)
    tool = make_tool(f"{name}_JR")
    tool.getAnalysisSet().cloneAndAppend(jr)
    setup_jr = out_dir / f"{name}_setup_JointReaction.xml"
    tool.printToXML(str(setup_jr))
    tool = osim.AnalyzeTool(str(setup_jr))
    t_run = time.perf_counter()
    _run_tool(tool, "JointReaction", out_dir / f"{name}_opensim.log")
    wall = time.perf_counter() - t_run
    table = out_dir / f"{name}_JR_JointReaction_ReactionLoads.sto"
    if not table.is_file():
        raise BackendError(f"OpenSim JointReaction wrote no table '{table}'.")
    labels, data, _ = read_storage(table)
    fcols = [i for i, lab in enumerate(labels) if lab.startswith(f"{joint}_on_")
             and lab[-3:] in ("_fx", "_fy", "_fz")]
    if len(fcols) != 3:
        raise BackendError(f"JointReaction table '{table}' has no force columns for '{joint}'.")
    force = data[:, fcols]
    return {
        "joint": joint,
        "on_body": (j.getChildFrame() if on_body == "child" else j.getParentFrame())
        .findBaseFrame().getName(),
        "in_frame": frame_path,
        "columns": [labels[i] for i in fcols],
        "table": str(table),
        "setup_file": str(setup_jr),
        "wall_time_s": round(wall, 4),
        "n_frames": int(data.shape[0]),
        "force_N": [[round(float(v), 4) for v in row] for row in force],
        "force_magnitude_N": [round(float(v), 4) for v in np.linalg.norm(force, axis=1)],
    }


def cmd_static_opt(args) -> dict:
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    console = out_dir / f"{args.name or Path(args.ik).stem}_console.txt"
    if console.exists():
        console.unlink()
    with _StdoutToFile(console):
        return static_optimization(
            args.model, args.ik, args.out_dir, frames=args.frames,
            first_frame=args.first_frame, t0=args.t0, t1=args.t1, reserves=args.reserves,
            reserve_force=args.reserve_force, disable_constraints=args.disable_constraint,
            lowpass_hz=args.lowpass, activation_exponent=args.activation_exponent,
            use_muscle_physiology=not args.no_muscle_physiology,
            convergence=args.convergence, max_iterations=args.max_iterations,
            joint_reaction=(None if args.joint_reaction.lower() == "none"
                            else args.joint_reaction),
            jr_on=args.jr_on, jr_frame=args.jr_frame, name=args.name,
            log_level=args.log_level, speeds=args.speeds,
        )


# ---------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m musclefit.crosscheck.opensim_ref",
        description="OpenSim reference computations for musclefit (runs without casadi).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("geometry", help="muscle lengths and moment arms at postures")
    g.add_argument("--model", required=True, help=".osim model file")
    g.add_argument("--postures", required=True, help="JSON postures file")
    g.add_argument("--out", required=True, help="output .npz file")
    g.add_argument("--muscles", nargs="+", help="muscle names (default: all)")
    g.add_argument("--moment-arm-coords", nargs="*", default=None,
                   help="coordinates for moment arms (default: those named in postures)")
    g.add_argument("--no-path-points", action="store_true", help="skip path points")
    g.add_argument("--assemble", action="store_true",
                   help="assemble (satisfy constraints) after setting coordinates")
    g.add_argument("--fd-step", type=float, default=0.0,
                   help="also give central-difference moment arms -dL/dq with this step "
                        "(rad or m; e.g. 1e-6); 0: off")
    g.add_argument("--log-level", default="error")
    g.set_defaults(func=cmd_geometry)

    r = sub.add_parser("random-postures", help="uniform random postures in coordinate ranges")
    r.add_argument("--model", required=True)
    r.add_argument("--coords", nargs="+", required=True)
    r.add_argument("--n", type=int, required=True)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--margin", type=float, default=0.0,
                   help="fraction of each range width kept away from both ends")
    r.add_argument("--out", required=True, help="output JSON file")
    r.add_argument("--log-level", default="error")
    r.set_defaults(func=cmd_random_postures)

    s = sub.add_parser("static-opt", help="OpenSim StaticOptimization + JointReaction")
    s.add_argument("--model", required=True)
    s.add_argument("--ik", required=True, help="inverse-kinematics .mot of the same model")
    s.add_argument("--out-dir", required=True)
    s.add_argument("--frames", type=int, help="number of IK rows to analyse")
    s.add_argument("--first-frame", type=int, default=0)
    s.add_argument("--t0", type=float)
    s.add_argument("--t1", type=float)
    s.add_argument("--reserves", default="model", choices=["model", "add", "replace", "none"])
    s.add_argument("--reserve-force", type=float, default=1.0,
                   help="optimal force of added reserves (N m or N)")
    s.add_argument("--disable-constraint", nargs="*", default=[],
                   help="constraints to disable (e.g. AC in the Seth model)")
    s.add_argument("--lowpass", type=float, default=6.0,
                   help="low-pass cut-off of the coordinates in Hz (<= 0: none)")
    s.add_argument("--speeds", default=None,
                   help="generalized speeds file (AnalyzeTool speeds_file) used instead "
                        "of the splined dq/dt; needs --lowpass 0")
    s.add_argument("--activation-exponent", type=float, default=2.0)
    s.add_argument("--no-muscle-physiology", action="store_true")
    s.add_argument("--convergence", type=float, default=1e-4)
    s.add_argument("--max-iterations", type=int, default=100)
    s.add_argument("--joint-reaction", default="GlenoHumeral",
                   help="joint for the JointReaction pass, or 'none'")
    s.add_argument("--jr-on", default="child", choices=["child", "parent"])
    s.add_argument("--jr-frame", default="parent",
                   help="frame of the reaction: parent, child, ground or a component path")
    s.add_argument("--name", help="base name of result files (default: IK file stem)")
    s.add_argument("--summary", help="also copy the JSON summary here")
    s.add_argument("--log-level", default="info",
                   help="OpenSim log level; 'info' (default) is needed for per-frame "
                        "performance and timing in the summary")
    s.set_defaults(func=cmd_static_opt)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = args.func(args)
        if getattr(args, "summary", None):
            Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
            Path(args.summary).write_text(json.dumps(summary, indent=1) + "\n")
    except MusclefitError as exc:
        return reply_error(exc)
    return reply(summary)


if __name__ == "__main__":
    sys.exit(main())
