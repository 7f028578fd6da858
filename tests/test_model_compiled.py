"""The compiled geometry (C code generation + the system compiler) gives the interpreted
function's numbers, through CasADi and through the ctypes path the solver uses."""
from __future__ import annotations

import numpy as np
import pytest

from musclefit import kinematics, pipeline, statics
from musclefit.motion import read_motion

from conftest import REPO

pytestmark = pytest.mark.slow  # compiling takes about a minute


def test_compiled_geometry_matches_the_interpreted_one(das4_compiled_cache, tmp_path, monkeypatch):
    import shutil

    import musclefit.model as mm

    tmp_path = tmp_path / "cache"
    shutil.copytree(das4_compiled_cache, tmp_path)  # the session's compile (conftest), not a second one
    monkeypatch.setenv("MUSCLEFIT_CACHE", str(tmp_path))
    monkeypatch.setattr(mm, "_MEMO", {})
    plain = mm.load_model("das4_shoulder", compiled=False)
    assert not plain.evaluator.compiled
    fast = mm.load_model("das4_shoulder", compiled=True)
    assert fast.evaluator.compiled and list(tmp_path.glob("*-geometry*.so"))
    mo = read_motion(REPO / "datasets" / "motion" / "seth2019" / "FLX01.csv")[::15]
    fr, _ = kinematics.frames_from_motion(plain, mo)
    a = statics.evaluate_geometry(plain, fr)
    b = statics.evaluate_geometry(fast, fr)
    for key in ("L", "W", "origins", "com"):
        assert np.allclose(a[key], b[key], rtol=0, atol=1e-12), key
    # the library's frame_data (joint centres, contacts, inertias) stands in for the model's
    assert fast.evaluator.native.frame_data is not None
    fa, fb = statics.frame_data(plain, fr), statics.frame_data(fast, fr)
    assert list(fa) == list(fb)
    for key in fa:
        assert fa[key].shape == fb[key].shape and np.allclose(fa[key], fb[key], rtol=0, atol=1e-14), key
    # a later load finds the library in the cache without compiling
    mm._MEMO.clear()
    again = mm.load_model("das4_shoulder")
    assert again.evaluator.compiled
    ra = pipeline.solve_frames(plain, fr)
    rb = pipeline.solve_frames(again, fr)
    assert [r.status for r in ra] == [r.status for r in rb]
    for x, y in zip(ra, rb):
        if x.tensions is not None:
            assert np.allclose(x.tensions, y.tensions, atol=1e-9)



@pytest.mark.parametrize("returncode, stderr, runs", [
    (0, "", 1),                                                                      # compiled
    (1, "gcc: error: unrecognized command-line option '-fno-semantic-interposition'", 2),  # refuses a flag
    (1, "clang: error: unknown argument: '-fno-math-errno'", 2),
    (-9, "", 1),                                                                     # killed: not again
    (-11, "", 1),
    (1, "gcc: fatal error: Killed signal terminated program cc1\ncompilation terminated.", 1),  # cc1 killed
    (1, "clang: error: unable to execute command: Killed", 1),
])
def test_the_compiler_is_run_without_the_flags_only_when_it_exits_with_an_error(monkeypatch, tmp_path, returncode,
                                                                                stderr, runs):
    """Plain -O2 is the fallback for a compiler that refuses the two -f flags (it exits with
    an error); a compile stopped by a signal (killed, out of memory) is not retried without
    them, which would store a slower library under the same tag."""
    import subprocess

    import musclefit.model as mm

    calls = []

    def fake_run(cmd, **kw):
        calls.append(cmd)
        first = len(calls) == 1
        return subprocess.CompletedProcess(cmd, returncode if first else 0, "", stderr if first else "")

    monkeypatch.setattr(subprocess, "run", fake_run)
    r = mm._run_compiler("cc", tmp_path / "geometry.c", tmp_path / "geometry.so")
    assert len(calls) == runs
    assert calls[0][1:1 + len(mm.COMPILE_FLAGS)] == list(mm.COMPILE_FLAGS)
    if runs == 2:
        assert r.returncode == 0 and "-fno-semantic-interposition" not in calls[1] and calls[1][1] == "-O2"
    else:
        assert r.returncode == returncode
