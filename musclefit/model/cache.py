"""The on-disk model cache: entries that are checked before anything loads them.

A cache entry is one file in the cache folder (:func:`musclefit.model.cache_dir`), named
``<label>-<key><kind>``: ``key`` is the build key (a hash of the model file's bytes, the
element set, the wrapping method, the musclefit and CasADi versions and the model-building
code), ``label`` a sanitised, length-limited form of the model's name for people reading the
folder (letters, digits and ``_`` only, so it can never hold a path separator or ``..``), and
``kind`` ``.casadi`` (CasADi's serialisation of the built functions) or
``-geometry-O2n.so`` (the compiled geometry; the tag is ``COMPILE_OPT``). Beside each entry is its manifest,
``<entry>.json``: the entry's SHA-256 and size, the build key, the musclefit and CasADi
versions, and the model file it was built from.

Why the manifest: CasADi's deserialiser and the dynamic loader trust their input, so a
damaged file can crash the process (a segmentation fault, a bus error) on every later run,
raise an error, or, worst, load and give slightly wrong numbers. So an entry is read into
memory and checked against its manifest *before* CasADi or ``ctypes`` sees it; the
functions are then deserialised from those very bytes (no window in which the file could
change between the check and its use). An entry that fails the check is deleted and built
again, with one warning line.

Writing: the entry, then its manifest (the manifest is the commit mark: an entry without
one is never used), each to a uniquely named temporary file in the cache folder that is
renamed into place; temporaries are removed on any exit of the writing code, and those of
dead processes by the next run. A cache folder that cannot be written (read-only, full)
costs one warning, and the run goes on without caching.

Eviction is per model file: the ``KEEP_PER_MODEL`` most recently used builds of each model
file are kept, builds of model files that no longer exist are removed, and no more than
``MAX_BUILDS`` builds are kept in all; the current builds of the shipped default model are
never removed by another model's write.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import shutil
import time
from pathlib import Path
from typing import Callable, Iterable

FORMAT = 1
KEEP_PER_MODEL = 3
# a safety net against many short-lived model files (tests, parameter studies): 24 builds of
# DAS4 are about 200 MB; a build evicted by it costs a rebuild of about a second
MAX_BUILDS = 24
# a temporary file of a process that still runs is left alone unless it is this old (a
# compile takes one to two minutes; a pid may be reused by an unrelated process)
LEFTOVER_AGE_S = 3600.0

_LOG = logging.getLogger("musclefit.cache")
_LABEL_MAX = 40
_KEY_RE = re.compile(r"[0-9a-f]{16,64}")
_KIND_RE = re.compile(r"\.casadi|-geometry-O[A-Za-z0-9]{0,4}\.so")
_NAME_RE = re.compile(r"(?P<label>[A-Za-z0-9_]{1,40})-(?P<key>[0-9a-f]{16,64})"
                      r"(?P<kind>\.casadi|-geometry-O[A-Za-z0-9]{0,4}\.so)(?P<manifest>\.json)?")
_TMP_RE = re.compile(r"(?P<final>.+)\.(?P<host>[0-9a-f]{8})-(?P<pid>[0-9]{1,10})-[0-9a-f]{12}\.(?:tmp|tmpdir)")


def _host() -> str:
    """A short token of this machine: a process id in a temporary's name means something only here."""
    try:
        node = os.uname().nodename
    except AttributeError:  # not POSIX
        import socket

        node = socket.gethostname()
    return hashlib.sha256(node.encode()).hexdigest()[:8]


_HOST = _host()
_WARNED: set = set()  # cache folders already said to be unusable in this process


def warn(message: str) -> None:
    """Say one line about the cache (a logging warning: one line on stderr by default)."""
    _LOG.warning(message)


def label(name: str) -> str:
    """A model name made safe for a file name: letters, digits and ``_``, at most 40 long.

    Parameters
    ----------
    name : str
        The model's ``name`` from its file (any text: it is not trusted).

    Returns
    -------
    str
        Never empty, never containing a path separator, a dot or ``..``.
    """
    s = re.sub(r"[^A-Za-z0-9_]+", "_", str(name)).strip("_")[:_LABEL_MAX].strip("_")
    return s or "model"


def _versions() -> dict:
    import casadi

    from .. import __version__

    return {"musclefit": __version__, "casadi": casadi.__version__}


def serialise_functions(funcs, names: Iterable[str]) -> bytes:
    """CasADi's serialisation of ``funcs[n]`` for each of ``names``, in that order.

    Raises
    ------
    RuntimeError
        When CasADi cannot serialise (it raises ``RuntimeError``).
    """
    import casadi as ca

    ser = ca.StringSerializer()
    for n in names:
        ser.pack(funcs[n])
    s = ser.encode()
    # CasADi writes the same characters to a file (FileSerializer) as to this string, one
    # of 16 letters per half byte; anything else would not survive the round trip
    if not s.isascii():
        raise RuntimeError("CasADi's serialisation is not ASCII text")
    return s.encode("ascii")


def deserialise_functions(data: bytes, names: Iterable[str], lazy: Iterable[str] = ()) -> tuple[dict, dict]:
    """The functions of :func:`serialise_functions`, from its (checked) bytes: ``(funcs,
    thunks)``, where each name in ``lazy`` (which must come after the others) is not
    unpacked yet but given as a function that unpacks it, in order, when first called."""
    import casadi as ca

    des = ca.StringDeserializer(data.decode("ascii"))
    names, lazy = list(names), set(lazy)
    eager = [n for n in names if n not in lazy]
    if names[:len(eager)] != eager:
        raise ValueError("the lazy functions must come last")
    funcs = {n: des.unpack() for n in eager}
    rest = names[len(eager):]
    done: dict = {}

    def thunk(name):
        def unpack():
            while name not in done:
                done[rest[len(done)]] = des.unpack()
            return done[name]
        return unpack
    return funcs, {n: thunk(n) for n in rest}


def _write_file(fh, data: bytes) -> None:
    """Write ``data`` to the open file ``fh`` (one place, so that tests can make it fail)."""
    fh.write(data)


def _pid_alive(pid: int) -> bool:
    if os.name != "posix":
        return True  # os.kill(pid, 0) would end the process on Windows: leave it to the age rule
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # another user's process (or a pid this system cannot have): leave it to the age rule
    except OSError:
        return True
    return True


class CacheFolder:
    """The cache folder: checked reads, atomic writes, cleaning and eviction, all inside it.

    Parameters
    ----------
    root : path
        The cache folder (need not exist yet; created on the first write).
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(os.path.abspath(os.fspath(root))).resolve()

    # -- names ------------------------------------------------------------------------
    def entry(self, label_: str, key: str, kind: str) -> Path:
        """The path of entry ``<label>-<key><kind>`` (``kind`` ``.casadi`` or ``-geometry-O2n.so``).

        Raises
        ------
        ValueError
            When a part would not make a plain file name of the cache (a programming error:
            labels come from :func:`label`, keys are hex digests).
        """
        name = f"{label_}-{key}{kind}"
        m = _NAME_RE.fullmatch(name)
        if m is None or m["manifest"] or not _KEY_RE.fullmatch(key) or not _KIND_RE.fullmatch(kind):
            raise ValueError(f"not a cache entry name: {name!r}")
        return self.root / name

    @staticmethod
    def manifest(path: Path) -> Path:
        return path.with_name(path.name + ".json")

    def _inside(self, path: Path) -> bool:
        """True when ``path`` names a file directly in the cache folder (what may be written
        or deleted: a symbolic link there is replaced or deleted itself, never followed)."""
        name = path.name
        if not name or name in (".", "..") or "/" in name or os.sep in name or (os.altsep and os.altsep in name):
            return False
        try:
            return path.parent.resolve() == self.root
        except OSError:
            return False

    def _tmp(self, final: Path, suffix: str = "tmp") -> Path:
        return final.with_name(f"{final.name}.{_HOST}-{os.getpid()}-{os.urandom(6).hex()}.{suffix}")

    # -- reading ----------------------------------------------------------------------
    def read(self, path: Path, expect: dict) -> tuple[bytes | None, str | None]:
        """The bytes of entry ``path`` if its manifest vouches for them.

        Parameters
        ----------
        path : Path
            An entry of :meth:`entry`.
        expect : dict
            Manifest fields that must have these values (``kind``, ``key``, ...); the file
            name, the size, the SHA-256 and the musclefit and CasADi versions are checked too.

        Returns
        -------
        (bytes or None, str or None)
            ``(data, None)`` for a good entry; ``(None, None)`` when there is none (or the
            folder cannot be read: warned once); ``(None, reason)`` for a bad entry, which has
            been deleted (where the folder allows).
        """
        man = self.manifest(path)
        reason = None
        for attempt in range(2):
            try:
                mtext = man.read_bytes()
            except (FileNotFoundError, NotADirectoryError):  # no entry, or no cache folder at all
                mtext = None
            except OSError as e:
                return None, self._unreadable(e)
            try:
                data = path.read_bytes()
            except (FileNotFoundError, NotADirectoryError):
                if mtext is not None:
                    self._unlink(man)  # a manifest whose entry was removed
                return None, None
            except OSError as e:
                return None, self._unreadable(e)
            reason = self._check(path, mtext, data, expect)
            if reason is None:
                with contextlib.suppress(OSError, NotImplementedError):
                    # most recently used: what eviction keeps (a link's own time, never its target's)
                    os.utime(path, follow_symlinks=False)
                return data, None
            # another process may be between writing the entry and writing its manifest
            # (or replacing both): look once more before calling the entry damaged
            if attempt == 0:
                time.sleep(0.05)
                try:
                    if mtext is not None and man.read_bytes() == mtext:
                        break
                except OSError:
                    break
        self.discard(path)
        return None, reason

    def _unusable(self, what: str, why: str) -> None:
        """Say once a process per folder that the cache cannot be used, and why."""
        if self.root not in _WARNED:
            _WARNED.add(self.root)
            warn(f"musclefit: cannot {what} the model cache in {self.root} ({why}); working without it, so the "
                 "next run builds the model again (set MUSCLEFIT_CACHE to a folder you can write)")

    def _unreadable(self, e: OSError) -> None:
        self._unusable("read", e.strerror or str(e))
        return None

    @staticmethod
    def _check(path: Path, mtext: bytes | None, data: bytes, expect: dict) -> str | None:
        """Why entry ``path`` with manifest text ``mtext`` and contents ``data`` is bad, or None."""
        if mtext is None:
            return "it has no manifest: an interrupted write, an older musclefit, or not musclefit's"
        try:
            man = json.loads(mtext.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            return "its manifest is not valid JSON"
        if not isinstance(man, dict) or man.get("format") != FORMAT:
            return "its manifest is not a musclefit cache manifest of this format"
        if man.get("key") != expect.get("key") or man.get("file") != path.name:
            return f"its manifest is that of another build ({man.get('file')!r})"
        for k, v in expect.items():
            if man.get(k) != v:
                return f"its manifest has {k} {man.get(k)!r}, this build {v!r}"
        have = _versions()
        if any(man.get(k) != v for k, v in have.items()):
            return (f"written by musclefit {man.get('musclefit')} with CasADi {man.get('casadi')}; this is "
                    f"musclefit {have['musclefit']} with CasADi {have['casadi']}")
        if man.get("size") != len(data):
            return f"{len(data)} bytes where its manifest says {man.get('size')}"
        if man.get("sha256") != hashlib.sha256(data).hexdigest():
            return "its SHA-256 differs from its manifest's"
        return None

    # -- writing ----------------------------------------------------------------------
    def store(self, path: Path, produce: Callable[[], bytes], fields: dict) -> bool:
        """Write entry ``path`` (the bytes ``produce()`` gives) and then its manifest.

        Parameters
        ----------
        path : Path
            An entry of :meth:`entry`.
        produce : callable
            Gives the entry's bytes (CasADi's serialisation: its ``RuntimeError`` is caught
            like the ``OSError`` of a read-only or full folder).
        fields : dict
            Manifest fields besides those this method sets (``key``, ``kind``, ...).

        Returns
        -------
        bool
            True when the entry is in the cache; False when it could not be written (warned
            once for the folder; nothing left behind).
        """
        wrote = False
        try:
            data = produce()
            man = {"format": FORMAT, **fields, "file": path.name, "size": len(data),
                   "sha256": hashlib.sha256(data).hexdigest(), **_versions(),
                   "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
            self.root.mkdir(parents=True, exist_ok=True)
            self._atomic_write(path, data)
            wrote = True
            self._atomic_write(self.manifest(path), (json.dumps(man, indent=1) + "\n").encode())
            return True
        except (OSError, RuntimeError) as e:
            if wrote:
                self._unlink(path)  # an entry without its manifest would only be discarded later
            if isinstance(e, OSError) and e.strerror:
                why = e.strerror
            else:  # CasADi's message: the last line of a C++ trace
                lines = str(e).strip().splitlines()
                why = lines[-1].strip() if lines else type(e).__name__
            self._unusable("write", why)
            return False

    def _atomic_write(self, final: Path, data: bytes) -> None:
        if not self._inside(final):
            raise OSError(f"{final} is not a file of the cache folder {self.root}")
        tmp = self._tmp(final)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            with os.fdopen(fd, "wb") as fh:
                _write_file(fh, data)
            os.replace(tmp, final)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)

    @contextlib.contextmanager
    def workdir(self, final: Path):
        """A private folder for building ``final`` (the C code and the compiler's output).

        In the cache folder when it is writable, so that the folder of a compile killed
        midway (out of memory, say) is removed by the next run; else in the system's
        temporary folder. Removed on any exit.
        """
        d = None
        try:
            if self._inside(final):
                self.root.mkdir(parents=True, exist_ok=True)
                d = self._tmp(final, "tmpdir")
                d.mkdir()
        except OSError:
            d = None
        if d is None:
            import tempfile

            d = Path(tempfile.mkdtemp(prefix="musclefit_cc_"))
        try:
            yield d
        finally:
            shutil.rmtree(d, ignore_errors=True)

    # -- removing ---------------------------------------------------------------------
    def _unlink(self, path: Path) -> None:
        if self._inside(path):
            with contextlib.suppress(OSError):
                os.unlink(path)

    def discard(self, path: Path) -> None:
        """Remove entry ``path``: its manifest first (so that no reader pairs it with another
        file), then the entry."""
        self._unlink(self.manifest(path))
        self._unlink(path)

    def clean_leftovers(self) -> None:
        """Remove temporaries of dead processes, entries never committed and stale manifests.

        A temporary is a leftover when it is older than ``LEFTOVER_AGE_S`` or its writer (a
        process of this machine) is gone; an entry without a manifest when it is that old.
        Only names of the cache's own patterns are touched; errors are ignored (a read-only
        folder keeps them).
        """
        try:
            names = os.listdir(self.root)
        except OSError:
            return
        present = set(names)
        now = time.time()
        for name in names:
            p = self.root / name
            t = _TMP_RE.fullmatch(name)
            if t is not None and _NAME_RE.fullmatch(t["final"]):
                try:
                    st = p.lstat()
                except OSError:
                    continue
                dead = t["host"] == _HOST and not _pid_alive(int(t["pid"]))
                if dead or now - st.st_mtime > LEFTOVER_AGE_S:
                    if p.is_dir() and not p.is_symlink():
                        if self._inside(p):
                            shutil.rmtree(p, ignore_errors=True)
                    else:
                        self._unlink(p)
                continue
            m = _NAME_RE.fullmatch(name)
            if m is None:
                continue
            if m["manifest"]:
                if name[:-len(".json")] not in present:
                    self._unlink(p)
            elif name + ".json" not in present:
                try:
                    old = now - p.lstat().st_mtime > LEFTOVER_AGE_S
                except OSError:
                    continue
                if old:
                    self._unlink(p)

    def builds(self) -> dict[str, dict]:
        """The committed builds in the folder: key -> files, model file, last use."""
        out: dict[str, dict] = {}
        try:
            names = os.listdir(self.root)
        except OSError:
            return out
        for name in names:
            m = _NAME_RE.fullmatch(name)
            if m is None:
                continue
            b = out.setdefault(m["key"], {"files": [], "model_path": None, "mtime": 0.0, "committed": False})
            p = self.root / name
            b["files"].append(p)
            try:
                b["mtime"] = max(b["mtime"], p.lstat().st_mtime)
            except OSError:
                pass
            if m["manifest"]:
                b["committed"] = True
                try:
                    doc = json.loads(p.read_text(encoding="utf-8"))
                    mp = doc.get("model_path") if isinstance(doc, dict) else None
                except (OSError, ValueError):
                    mp = None
                if isinstance(mp, str) and (b["model_path"] is None or m["kind"] == ".casadi"):
                    b["model_path"] = mp
        return {k: b for k, b in out.items() if b["committed"]}

    def prune(self, current: str, protected: Iterable[str] = (), keep: int | None = None,
              max_builds: int | None = None) -> list[str]:
        """Evict old builds: per model file all but the ``keep`` most recently used, those of
        model files that are gone, and the oldest beyond ``max_builds`` in all.

        Parameters
        ----------
        current : str
            The key just written (never evicted).
        protected : iterable of str
            Keys never evicted (the shipped default model's current builds).
        keep, max_builds : int, optional
            Default ``KEEP_PER_MODEL`` and ``MAX_BUILDS`` (read when called).

        Returns
        -------
        list of str
            The keys evicted.
        """
        keep = KEEP_PER_MODEL if keep is None else keep
        max_builds = MAX_BUILDS if max_builds is None else max_builds
        safe = {current, *protected}
        builds = sorted(self.builds().items(), key=lambda kv: kv[1]["mtime"], reverse=True)
        evict = set()
        seen: dict[str, int] = {}
        for key, b in builds:
            mp = b["model_path"]
            if mp is None:
                continue  # no model file recorded: left to the overall limit
            n = seen[mp] = seen.get(mp, 0) + 1
            if key in safe:
                continue
            try:
                gone = not os.path.exists(mp)
            except (OSError, ValueError):
                gone = False
            if n > keep or gone:
                evict.add(key)
        left = [key for key, _ in builds if key not in evict and key not in safe]
        n_safe = sum(1 for key, _ in builds if key in safe)
        evict.update(left[max(0, max_builds - n_safe):])
        for key, b in builds:
            if key in evict:
                # manifests first: a reader never finds an entry vouched for that is half gone
                for p in sorted(b["files"], key=lambda p: not p.name.endswith(".json")):
                    self._unlink(p)
        return sorted(evict)
