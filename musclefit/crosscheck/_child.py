"""The protocol between musclefit and its OpenSim child processes, both sides.

OpenSim runs in a child Python process (``python -m musclefit.crosscheck.<module>``), so that
``import opensim`` never shares a process with CasADi and a crash of OpenSim cannot take
musclefit down. The child prints its JSON summary as the last ``{...}`` line of stdout; a
musclefit error in the child (a bad model path, an unknown muscle, ...) is printed as one
stderr line ``MUSCLEFIT_ERROR {"kind": ..., "message": ...}`` and raised again in the parent
as the same exception class; any other failure (a crash, an OpenSim exception) is raised as
:class:`~musclefit.errors.BackendError` with the tail of the child's output.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

ERROR_PREFIX = "MUSCLEFIT_ERROR "


def child_env() -> dict[str, str]:
    """Environment for the child: this copy of musclefit importable there."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def run_child(cmd: Sequence[str], what: str, *, timeout: float | None = None, cwd=None,
              summary: bool = True) -> dict[str, Any] | None:
    """Run the child ``cmd`` and return its JSON summary (None with ``summary=False``).

    ``what`` names the run in messages (``"OpenSim ScaleTool"``).

    Raises
    ------
    MusclefitError (its subclass the child raised)
        A musclefit error in the child.
    BackendError
        A timeout, a non-zero exit status, or no JSON summary.
    """
    from musclefit.errors import BackendError, ModelFileError, MotionDataError, MusclefitError, ProblemError

    kinds = {c.__name__: c for c in (MusclefitError, ModelFileError, MotionDataError, ProblemError, BackendError)}
    try:
        proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                              env=child_env())
    except subprocess.TimeoutExpired as exc:
        raise BackendError(f"{what} did not finish within {timeout} s") from exc
    for line in proc.stderr.splitlines():
        if line.startswith(ERROR_PREFIX):
            info = json.loads(line[len(ERROR_PREFIX):])
            raise kinds.get(info.get("kind"), MusclefitError)(info["message"])
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
        raise BackendError(f"{what} failed (exit status {proc.returncode}):\n{tail}")
    if not summary:
        return None
    lines = [ln for ln in proc.stdout.strip().splitlines() if ln.startswith("{")]
    if not lines:
        raise BackendError(f"{what} printed no JSON summary")
    return json.loads(lines[-1])


def reply(summary: dict) -> int:
    """Child side: print the JSON summary as the last line of stdout; exit status 0."""
    sys.stdout.flush()
    print(json.dumps(summary), flush=True)
    return 0


def reply_error(exc: BaseException) -> int:
    """Child side: report a musclefit error to the parent (one stderr line); exit status 2."""
    sys.stdout.flush()
    print(ERROR_PREFIX + json.dumps({"kind": type(exc).__name__, "message": str(exc)}), file=sys.stderr, flush=True)
    return 2
