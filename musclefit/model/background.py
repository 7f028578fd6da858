"""Compiling a model's geometry in the background at first use.

The compiled geometry (``musclefit compile``, about a minute of one core) makes every
later frame about five times faster; before this module a user had to know to run it.
Now the first :func:`musclefit.load_model` of a model without a compiled library in the
cache starts ``python -m musclefit.model.background MODEL ELEMENTS`` as a detached, niced
child process and goes on with the interpreted geometry: the first run does not wait, and
the runs after the compile has finished load the library (checked against its manifest
like any cache entry).

Only one compile per library runs at a time: a lock file ``<library>.compiling`` holds
the child's process id, and a lock whose process is gone is stale and replaced. Nothing is
started without a C compiler on the PATH, when the cache folder cannot be written, or when
a model has more than :data:`MAX_ELEMENTS` elements, or
the environment variable ``MUSCLEFIT_BACKGROUND_COMPILE`` is ``0`` (the test suite sets it;
batch schedulers that count child processes may want it too). The child's output goes to
``<library>.compiling.log`` in the cache, removed when the compile succeeds.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ENV = "MUSCLEFIT_BACKGROUND_COMPILE"

#: Models with more elements are not compiled in the background: the C compiler's time and
#: memory grow faster than the model (DAS4's 103 elements: about a minute and 1.2 GB; 824
#: elements: more than 40 minutes and 2.7 GB, measured), which no user expects from a run
#: that looked finished. ``musclefit compile`` still compiles them when asked.
MAX_ELEMENTS = 300


def enabled() -> bool:
    return os.environ.get(ENV, "1").strip().lower() not in ("0", "no", "false", "off")


def lock_path(lib: Path) -> Path:
    return lib.with_name(lib.name + ".compiling")


def running(lib: Path) -> int | None:
    """The process id of a live background compile of ``lib``, or None."""
    try:
        pid = int(lock_path(lib).read_text().strip() or "0")
    except (OSError, ValueError):
        return None
    from .cache import _pid_alive

    return pid if pid > 0 and _pid_alive(pid) else None


def start_background_compile(folder, lib: Path, model_path: Path, elements: str,
                             n_elements: int = 0) -> int | None:
    """Start compiling ``lib`` for ``model_path`` in a detached child; its pid, or None
    when nothing was started (disabled, no compiler, already running, cache not writable,
    more than :data:`MAX_ELEMENTS` elements)."""
    if not enabled() or n_elements > MAX_ELEMENTS:
        return None
    if shutil.which(os.environ.get("CC", "gcc")) is None and shutil.which("cc") is None:
        return None
    if running(lib) is not None:
        return None
    lock = lock_path(lib)
    try:
        lib.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(lib.parent, os.W_OK):
            return None
        log = open(lock.with_name(lock.name + ".log"), "wb")
    except OSError:
        return None
    env = dict(os.environ, **{ENV: "0"})  # the child's own load must not start another
    try:
        p = subprocess.Popen([sys.executable, "-m", "musclefit.model.background", str(model_path), elements],
                             stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                             start_new_session=True, close_fds=True)
    except OSError:
        log.close()
        return None
    finally:
        pass
    log.close()
    try:
        lock.write_text(f"{p.pid}\n")
    except OSError:
        pass
    return p.pid


def _main(argv: list[str]) -> int:
    model_path, elements = argv[0], argv[1]
    try:
        os.nice(10)
    except OSError:
        pass
    from . import cache_dir, load_model
    from .cache import CacheFolder

    lib_lock = None
    try:
        m = load_model(model_path, elements=elements, compiled=True)
        ok = m.evaluator.compiled
    except Exception as e:  # noqa: BLE001  reported in the log; the foreground runs never see it
        print(f"background compile of {model_path} failed: {e}", file=sys.stderr)
        ok = False
    folder = CacheFolder(cache_dir())
    for lock in folder.root.glob("*.compiling"):
        try:
            if int(lock.read_text().strip() or "0") == os.getpid():
                lib_lock = lock
        except (OSError, ValueError):
            pass
    if lib_lock is not None:
        try:
            lib_lock.unlink()
            if ok:
                lib_lock.with_name(lib_lock.name + ".log").unlink()
        except OSError:
            pass
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
