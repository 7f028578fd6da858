"""Cross-checks of musclefit against OpenSim 4.6, through a subprocess.

OpenSim bundles its own libcasadi, so ``opensim`` and ``casadi`` cannot live in one
Python process. Everything OpenSim computes for musclefit is therefore done by
``python -m musclefit.crosscheck.opensim_ref <command>`` in a child process; the
functions here (standard library and numpy only, importable next to casadi) write the
inputs, run the child, and load its JSON / NPZ results.

Sign convention of moment arms (OpenSim's ``Muscle.computeMomentArm``):

.. math::

    r_{mj}(q) = -\\frac{\\partial L_m}{\\partial q_j},

so a positive moment arm means muscle :math:`m` shortens when coordinate :math:`j`
increases and its tension :math:`F_m > 0` produces the generalized force
:math:`\\tau_j = r_{mj} F_m > 0`. The tests check this against central finite
differences of OpenSim's own lengths.

Example
-------
>>> from musclefit.crosscheck import opensim_available, opensim_muscle_geometry
>>> if opensim_available():                                    # doctest: +SKIP
...     g = opensim_muscle_geometry("das4_v4.osim", ["GH_z"], [[0.3], [0.6]],
...                                 muscles=["delt_scap_5"], moment_arm_coords=["GH_z"])
...     g["length"].shape, g["moment_arm"].shape
((2, 1), (2, 1, 1))
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from musclefit.crosscheck._child import child_env, run_child
from musclefit.crosscheck._sto import read_storage
from musclefit.errors import ProblemError

__all__ = [
    "opensim_available",
    "run_opensim_command",
    "opensim_muscle_geometry",
    "opensim_random_postures",
    "opensim_static_optimization",
    "read_storage",
]

_MODULE = "musclefit.crosscheck.opensim_ref"
_child_env = child_env  # the name the other modules import


@lru_cache(maxsize=1)
def opensim_available() -> bool:
    """True if ``import opensim`` works in a child process of this interpreter.

    The check runs in a subprocess because importing opensim here would crash a process
    that has imported casadi. The answer is cached for the life of the process.
    """
    try:
        proc = subprocess.run(
            [sys.executable, "-c", "import opensim"],
            capture_output=True, timeout=120, env=_child_env(),
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def run_opensim_command(args: Sequence[str], timeout: float | None = None,
                        cwd: str | os.PathLike | None = None) -> dict[str, Any]:
    """Run ``python -m musclefit.crosscheck.opensim_ref *args`` and return its summary.

    The child prints its JSON summary as the last line of stdout. A musclefit error in
    the child (bad model path, unknown muscle, ...) comes back as one stderr line
    ``MUSCLEFIT_ERROR {...}`` and is re-raised here as the same exception class; any
    other failure (crash, OpenSim exception) is raised as :class:`BackendError` with the
    tail of the child's output.
    """
    cmd = [sys.executable, "-m", _MODULE, *map(str, args)]
    return run_child(cmd, f"OpenSim command `{' '.join(cmd[2:5])}`", timeout=timeout, cwd=cwd)


def _postures_as_dicts(coord_names: Sequence[str] | None,
                       postures) -> list[dict[str, float]]:
    if len(postures) and isinstance(postures[0], Mapping):
        return [{str(k): float(v) for k, v in p.items()} for p in postures]
    arr = np.atleast_2d(np.asarray(postures, dtype=float))
    if coord_names is None or arr.shape[1] != len(coord_names):
        raise ProblemError(
            f"postures given as an array of shape {arr.shape} need coord_names with "
            f"{arr.shape[1]} names (got {None if coord_names is None else len(coord_names)})."
        )
    return [dict(zip(map(str, coord_names), map(float, row))) for row in arr]


def opensim_muscle_geometry(
    model_path: str | os.PathLike,
    coord_names: Sequence[str] | None,
    postures,
    muscles: Sequence[str] | None = None,
    moment_arm_coords: Sequence[str] | None = None,
    with_path_points: bool = False,
    assemble: bool = False,
    fd_step: float = 0.0,
    out: str | os.PathLike | None = None,
    timeout: float | None = None,
) -> dict[str, Any]:
    r"""OpenSim path lengths and moment arms of muscles at given postures.

    Parameters
    ----------
    model_path : path to an ``.osim`` model.
    coord_names : names of the columns of ``postures`` when it is an array; ignored
        when ``postures`` is a list of ``{coordinate: value}`` dicts.
    postures : array (n_post, n_coord) or list of dicts; values in the coordinate's
        internal unit (rad, m). Coordinates not given keep their model default.
    muscles : muscle names (default: all muscles of the model).
    moment_arm_coords : coordinates :math:`q_j` for the moment arms (default:
        ``coord_names``, else every coordinate named in the postures, in model order).
    with_path_points : also return the current path points in ground.
    assemble : satisfy the model's kinematic constraints after setting the postures.
    fd_step : if positive, also return ``moment_arm_fd``, central differences
        :math:`-(L(q + h e_j) - L(q - h e_j))/2h` of OpenSim's lengths with step h.
    out : keep the ``.npz`` here (default: a temporary file, deleted).

    Returns
    -------
    dict with ``length`` (n_post, n_mus) in m, ``moment_arm`` (n_post, n_mus, n_coord)
    with :math:`r_{mj} = -\partial L_m/\partial q_j`, ``muscles``,
    ``moment_arm_coords``, ``coordinates`` and ``q`` (n_post, all coordinates as set),
    ``out_of_range``, ``wall_time_s``; with path points also ``path_points`` (K, 3),
    ``path_point_body`` (K,) and ``path_point_count`` (n_post, n_mus), the points of
    posture k, muscle m being the next ``path_point_count[k, m]`` rows in row-major
    (posture, muscle) order.
    """
    plist = _postures_as_dicts(coord_names, postures)
    if moment_arm_coords is None and coord_names is not None:
        moment_arm_coords = list(coord_names)
    with tempfile.TemporaryDirectory(prefix="musclefit_geom_") as tmp:
        ppath = Path(tmp) / "postures.json"
        ppath.write_text(json.dumps({"postures": plist}))
        npz = Path(out) if out is not None else Path(tmp) / "geometry.npz"
        args = ["geometry", "--model", Path(model_path).resolve(), "--postures", ppath,
                "--out", npz.resolve()]
        if muscles:
            args += ["--muscles", *muscles]
        if moment_arm_coords is not None:
            args += ["--moment-arm-coords", *moment_arm_coords]
        if not with_path_points:
            args.append("--no-path-points")
        if assemble:
            args.append("--assemble")
        if fd_step > 0:
            args += ["--fd-step", repr(float(fd_step))]
        run_opensim_command(args, timeout=timeout)
        with np.load(npz) as data:
            result = {}
            for key in data.files:
                value = data[key]
                if value.dtype.kind in "US":
                    value = value.tolist() if value.ndim else str(value)
                elif value.ndim == 0:
                    value = value.item()
                result[key] = value
    if not with_path_points:
        for key in ("path_points", "path_point_body", "path_point_count"):
            result.pop(key, None)
    return result


def opensim_random_postures(model_path: str | os.PathLike, coord_names: Sequence[str],
                            n: int, seed: int = 0, margin: float = 0.0,
                            out: str | os.PathLike | None = None) -> dict[str, Any]:
    """Postures drawn uniformly inside the model's coordinate ranges (seeded).

    Returns the JSON written by ``random-postures``: ``postures`` (list of dicts),
    ``coordinates``, ``ranges`` (after the margin), ``seed``.
    """
    with tempfile.TemporaryDirectory(prefix="musclefit_post_") as tmp:
        path = Path(out) if out is not None else Path(tmp) / "postures.json"
        run_opensim_command(["random-postures", "--model", Path(model_path).resolve(),
                             "--coords", *coord_names, "--n", int(n), "--seed", int(seed),
                             "--margin", float(margin), "--out", path.resolve()])
        return json.loads(path.read_text())


def opensim_static_optimization(
    model_path: str | os.PathLike,
    ik_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    frames: int | None = None,
    first_frame: int = 0,
    t0: float | None = None,
    t1: float | None = None,
    reserves: str = "model",
    reserve_force: float = 1.0,
    disable_constraints: Sequence[str] = (),
    lowpass_hz: float = 6.0,
    joint_reaction: str | None = "GlenoHumeral",
    jr_frame: str = "parent",
    extra_args: Sequence[str] = (),
    timeout: float | None = None,
) -> dict[str, Any]:
    """Run OpenSim's StaticOptimization (+ JointReaction) on an IK file; see
    :func:`musclefit.crosscheck.opensim_ref.static_optimization` for the problem solved.

    Returns the summary dict (``n_frames``, ``wall_time_s``, ``time_per_frame_s``,
    ``forces_table``, ``failed_frame_times``, ``reserves``, ``joint_reaction`` with
    ``force_magnitude_N`` per frame, ...). Load the force table with :func:`read_storage`.
    """
    args = ["static-opt", "--model", Path(model_path).resolve(), "--ik",
            Path(ik_path).resolve(), "--out-dir", Path(out_dir).resolve(),
            "--reserves", reserves, "--reserve-force", float(reserve_force),
            "--lowpass", float(lowpass_hz), "--jr-frame", jr_frame,
            "--joint-reaction", joint_reaction or "none"]
    if frames is not None:
        args += ["--frames", int(frames), "--first-frame", int(first_frame)]
    if t0 is not None:
        args += ["--t0", float(t0)]
    if t1 is not None:
        args += ["--t1", float(t1)]
    if disable_constraints:
        args += ["--disable-constraint", *disable_constraints]
    args += list(extra_args)
    return run_opensim_command(args, timeout=timeout)
