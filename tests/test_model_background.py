"""The geometry compiled in the background at first use: the first load does not wait, the
next loads get the library, one compile at a time, and it can be switched off."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest

LOAD = ("import time, musclefit; t = time.perf_counter(); m = musclefit.load_model(); "
        "print('native' if m.evaluator.compiled else 'interpreted', time.perf_counter() - t)")


def _load(cache, on=True):
    env = dict(os.environ, MUSCLEFIT_CACHE=str(cache), MUSCLEFIT_BACKGROUND_COMPILE="1" if on else "0")
    r = subprocess.run([sys.executable, "-c", LOAD], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    kind, secs = r.stdout.split()
    return kind, float(secs)


def _locks(cache):
    return sorted(cache.glob("*.compiling"))


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
def test_first_load_starts_a_compile_and_the_next_load_uses_it(tmp_path):
    from musclefit.model.background import running

    cache = tmp_path / "cache"
    kind, secs = _load(cache)
    assert kind == "interpreted"  # the first run did not wait for the compiler
    locks = _locks(cache)
    assert len(locks) == 1
    lib = locks[0].with_name(locks[0].name[:-len(".compiling")])
    pid = running(lib)
    assert pid is not None
    kind2, _ = _load(cache)  # while it compiles: interpreted again, and no second compile
    assert kind2 == "interpreted" and _locks(cache) == locks and running(lib) == pid
    t0 = time.time()
    while running(lib) is not None and time.time() - t0 < 900:
        time.sleep(2)
    assert running(lib) is None
    assert not _locks(cache) and not list(cache.glob("*.compiling.log"))  # cleaned after success
    kind3, _ = _load(cache)
    assert kind3 == "native" and lib.exists()


def test_switched_off_starts_nothing(tmp_path):
    cache = tmp_path / "cache"
    kind, _ = _load(cache, on=False)
    assert kind == "interpreted" and not _locks(cache)


def test_a_stale_lock_is_replaced(tmp_path, monkeypatch):
    from musclefit.model import background as bg

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    lib = tmp_path / "x-geometry-O2.so"
    bg.lock_path(lib).write_text(dead.stdout)
    assert bg.running(lib) is None  # its process is gone
    started = []
    monkeypatch.setattr(bg.subprocess, "Popen", lambda *a, **k: started.append(a) or type("P", (), {"pid": 4242})())
    monkeypatch.setenv(bg.ENV, "1")
    assert bg.start_background_compile(None, lib, tmp_path / "m.toml", "all") == 4242
    assert bg.lock_path(lib).read_text().strip() == "4242" and started


def test_a_large_model_is_not_compiled_in_the_background(tmp_path, monkeypatch):
    from musclefit.model import background as bg

    monkeypatch.setenv(bg.ENV, "1")
    monkeypatch.setattr(bg.subprocess, "Popen", lambda *a, **k: pytest.fail("started a compile"))
    lib = tmp_path / "x-geometry-O2.so"
    assert bg.start_background_compile(None, lib, tmp_path / "m.toml", "all", bg.MAX_ELEMENTS + 1) is None
    assert not bg.lock_path(lib).exists()
