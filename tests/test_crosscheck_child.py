"""The parent-child protocol of the OpenSim cross-checks (musclefit.crosscheck._child), on
stand-in children: a summary, a musclefit error, a crash, silence, a hang."""
from __future__ import annotations

import json
import sys

import pytest

from musclefit.crosscheck._child import ERROR_PREFIX, child_env, reply, reply_error, run_child
from musclefit.errors import BackendError, MotionDataError


def _child(code: str):
    return [sys.executable, "-c", code]


def test_summary_is_the_last_json_line():
    out = run_child(_child("print('opensim banner {not json'); print('{\"a\": 1}'); print('{\"b\": 2}')"), "stand-in")
    assert out == {"b": 2}
    assert run_child(_child("pass"), "stand-in", summary=False) is None


def test_a_musclefit_error_comes_back_as_its_class():
    code = (f"import sys, json; print({ERROR_PREFIX!r} + json.dumps({{'kind': 'MotionDataError', 'message': "
            "'trial.trc: no such file'}), file=sys.stderr); sys.exit(2)")
    with pytest.raises(MotionDataError, match="trial.trc: no such file"):
        run_child(_child(code), "stand-in")


def test_crash_silence_and_hang_are_backend_errors():
    with pytest.raises(BackendError, match=r"stand-in failed \(exit status 3\):\nboom"):
        run_child(_child("import sys; print('boom', file=sys.stderr); sys.exit(3)"), "stand-in")
    with pytest.raises(BackendError, match="stand-in printed no JSON summary"):
        run_child(_child("print('done')"), "stand-in")
    with pytest.raises(BackendError, match="stand-in did not finish within 0.5 s"):
        run_child(_child("import time; time.sleep(5)"), "stand-in", timeout=0.5)


def test_child_side_and_environment(capsys):
    assert reply({"x": 1}) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == {"x": 1}
    assert reply_error(MotionDataError("bad")) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(ERROR_PREFIX) and json.loads(err[len(ERROR_PREFIX):]) == {"kind": "MotionDataError",
                                                                                  "message": "bad"}
    import os
    from pathlib import Path

    import musclefit

    env = child_env()
    assert env["PYTHONPATH"].split(os.pathsep)[0] == str(Path(musclefit.__file__).resolve().parents[1])
