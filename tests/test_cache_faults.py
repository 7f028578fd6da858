"""The model cache under fault injection (issue 13): damaged, foreign, unwritable, hostile.

Every damaged entry is loaded in a subprocess, since without the manifest check a damaged
CasADi serialisation or shared library can crash the process (a segmentation fault, a bus
error) and must not take pytest with it. Each child must exit 0, say one warning line and
give the muscle lengths of a clean build. Every test has its own ``MUSCLEFIT_CACHE`` under
``tmp_path``: the user's cache is never touched.

The byte-flip campaign of the quick set runs on an 8-element copy of the DAS4 model (fixed
paths, the thorax ellipsoid of serratus, sphere and cylinder wraps: the same kinds of
CasADi nodes as the full model, a 1.4 MB entry that builds in 0.2 s); the slow set repeats
it on the full default model and on its compiled geometry library.
"""
from __future__ import annotations

import errno
import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import musclefit.model as mm
from musclefit.model import cache as mc

from conftest import REPO

DAS4 = REPO / "datasets" / "models" / "das4_shoulder.toml"
# fixed points, the thorax ellipsoid (serratus), sphere (deltoid) and cylinder wraps
SMALL = ("trap_scap_1", "serr_ant_1", "serr_ant_5", "delt_scap_1", "infra_1", "supra_1", "subscap_1", "bic_l")
TINY = ("trap_scap_1", "rhomboid_1")  # fixed points only: its geometry compiles in a few seconds
FUNCS = {"kind": "functions"}
CHILD = r"""
import json, sys
import musclefit.model as mm
compiled = {"none": None, "true": True, "false": False}[sys.argv[2]]
m = mm.load_model(sys.argv[1], compiled=compiled)
print(json.dumps({"L": m.muscle_lengths().tolist(), "native": m.evaluator.compiled}))
"""


# --------------------------------------------------------------------------- helpers
def write_model(path: Path, muscles: tuple[str, ...] | None = None, name: str | None = None,
                extra: str = "") -> Path:
    """A copy of the DAS4 model file with only ``muscles`` (all when None), renamed to ``name``."""
    text = DAS4.read_text()
    if muscles is not None:
        head, *blocks = re.split(r"(?m)^(?=\[\[muscle\]\])", text)
        keep = [b for b in blocks if re.search(r'(?m)^name = "([^"]+)"', b).group(1) in muscles]
        assert len(keep) == len(muscles)
        text = head + "".join(keep)
    if name is not None:
        text = text.replace('name = "das4_shoulder"', f"name = {json.dumps(name)}", 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + extra)
    return path


def child_env(cache: Path) -> dict:
    env = dict(os.environ, MUSCLEFIT_CACHE=str(cache))
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


def run_child(cache: Path, model: Path | str, compiled: str = "none", timeout: float = 600) -> dict:
    """Load ``model`` in a fresh interpreter; its exit code, lengths and cache warning lines."""
    r = subprocess.run([sys.executable, "-c", CHILD, str(model), compiled], capture_output=True, text=True,
                       env=child_env(cache), cwd=REPO, timeout=timeout)
    out = json.loads(r.stdout.strip().splitlines()[-1]) if r.returncode == 0 and r.stdout.strip() else {}
    return {"rc": r.returncode, "L": np.array(out.get("L", [])), "native": out.get("native"),
            "stderr": r.stderr, "said": [s for s in r.stderr.splitlines() if s.startswith("musclefit:")]}


def entries(folder: Path, pattern: str = "*.casadi") -> list[Path]:
    return sorted(folder.glob(pattern))


def key_of(entry: Path) -> str:
    return mc._NAME_RE.fullmatch(entry.name)["key"]


def entry_is_good(entry: Path, **expect) -> bool:
    data, reason = mc.CacheFolder(entry.parent).read(entry, {"key": key_of(entry), **expect})
    return data is not None


def said(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "musclefit.cache"]


def copy_cache(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def flip(path: Path, pos: int, mask: int) -> None:
    b = bytearray(path.read_bytes())
    b[pos] ^= mask
    path.write_bytes(bytes(b))


def truncate(path: Path, n: int) -> None:
    path.write_bytes(path.read_bytes()[:n])


def files_under(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch, caplog):
    """Every test its own empty cache folder, an empty process memo, warnings said afresh."""
    monkeypatch.setenv("MUSCLEFIT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(mm, "_MEMO", {})
    monkeypatch.setattr(mc, "_WARNED", set())
    caplog.set_level("WARNING", logger="musclefit.cache")
    return tmp_path / "cache"


def load(model, **kw):
    mm._MEMO.clear()
    return mm.load_model(model, **kw)


# --------------------------------------------------------------------------- damaged functions
@pytest.fixture(scope="module")
def small_clean(tmp_path_factory):
    """The 8-element model built by a child into a clean cache: (model, cache, lengths)."""
    d = tmp_path_factory.mktemp("small")
    model = write_model(d / "small.toml", SMALL)
    r = run_child(d / "cache", model)
    assert r["rc"] == 0 and not r["said"], r["stderr"]
    return model, d / "cache", r["L"]


def damages(size: int, n: int, seed: int) -> list[tuple[str, callable]]:
    """``n`` seeded byte flips, one in each of ``n`` equal spans of the file (the first and
    the last byte among them), and three truncations."""
    rng = np.random.default_rng(seed)
    edges = np.linspace(0, size, n + 1).astype(int)
    pos = [int(rng.integers(a, b)) for a, b in zip(edges[:-1], edges[1:])]
    pos[0], pos[-1] = 0, size - 1
    out = []
    for p in pos:
        mask = int(rng.integers(1, 256))
        out.append((f"byte {p} ^ {mask:#04x}", lambda f, p=p, mask=mask: flip(f, p, mask)))
    for n_keep in (0, size // 2, size - 1):
        out.append((f"truncated to {n_keep} bytes", lambda f, n_keep=n_keep: truncate(f, n_keep)))
    return out


def campaign(model: Path, clean: Path, L0: np.ndarray, work: Path, n: int, seed: int, workers: int = 2):
    """Damage the entry of ``clean`` in fresh copies and load each in a child; the failures."""
    (entry,) = entries(clean)
    cases = damages(entry.stat().st_size, n, seed)

    def one(i):
        what, damage = cases[i]
        folder = copy_cache(clean, work / f"c{i:02d}")
        damage(folder / entry.name)
        r = run_child(folder, model)
        problems = []
        if r["rc"] != 0:
            problems.append(f"exit {r['rc']}: {r['stderr'][-300:]}")
        else:
            if len(r["said"]) != 1 or f"cached model build {entry.name} was damaged" not in r["said"][0]:
                problems.append(f"said {r['said']}")
            if r["L"].shape != L0.shape or np.abs(r["L"] - L0).max() > 1e-12:
                problems.append("lengths differ from a clean build's")
            if "Traceback" in r["stderr"]:
                problems.append(r["stderr"][-300:])
            if not entry_is_good(folder / entry.name, **FUNCS):
                problems.append("the entry was not rebuilt")
        return what, problems

    with ThreadPoolExecutor(workers) as ex:
        results = list(ex.map(one, range(len(cases))))
    return [f"{what}: {'; '.join(p)}" for what, p in results if p]


def test_byte_flips_and_truncations_of_the_functions_are_rebuilt(small_clean, tmp_path):
    model, clean, L0 = small_clean
    bad = campaign(model, clean, L0, tmp_path, n=40, seed=13)
    assert not bad, "\n".join(bad)


@pytest.mark.slow
def test_byte_flips_of_the_default_models_functions_are_rebuilt(tmp_path):
    clean = tmp_path / "clean"
    r = run_child(clean, "das4_shoulder", "false")
    assert r["rc"] == 0 and not r["said"], r["stderr"]
    bad = campaign(DAS4, clean, r["L"], tmp_path, n=16, seed=2005)
    assert not bad, "\n".join(bad)


def test_damaged_manifests_never_serve_other_numbers(small_clean, tmp_path, monkeypatch, caplog):
    """A flipped manifest byte either leaves a good entry usable or gets it rebuilt."""
    model, clean, L0 = small_clean
    (entry,) = entries(clean)
    man = mc.CacheFolder.manifest(entry)
    size = man.stat().st_size
    rng = np.random.default_rng(7)
    for i, p in enumerate(rng.choice(size, 12, replace=False)):
        folder = copy_cache(clean, tmp_path / f"m{i}")
        flip(folder / man.name, int(p), int(rng.integers(1, 256)))
        monkeypatch.setenv("MUSCLEFIT_CACHE", str(folder))
        caplog.clear()
        m = load(model)
        assert np.abs(m.muscle_lengths() - L0).max() <= 1e-12
        assert len(said(caplog)) <= 1
        assert entry_is_good(folder / entry.name, **FUNCS)


def test_a_foreign_or_unvouched_entry_under_the_right_name_is_rebuilt(tmp_path, own_cache, caplog):
    a = write_model(tmp_path / "a.toml", SMALL)
    b = write_model(tmp_path / "b.toml", SMALL[:4])
    La = load(a).muscle_lengths()
    load(b)
    (ea,) = [e for e in entries(own_cache) if e.name.endswith(f"{load(a).cache_key}.casadi")]
    (eb,) = [e for e in entries(own_cache) if e != ea]
    man = mc.CacheFolder.manifest
    good = {p: p.read_bytes() for p in (ea, man(ea))}

    def restore():
        for p, data in good.items():
            p.write_bytes(data)

    def foreign_bytes():
        shutil.copyfile(eb, ea)

    def foreign_pair():
        shutil.copyfile(eb, ea)
        shutil.copyfile(man(eb), man(ea))

    def no_manifest():  # what musclefit before the manifests left
        man(ea).unlink()

    def other_versions():
        doc = json.loads(man(ea).read_text())
        doc["casadi"] = "3.5.5"
        man(ea).write_text(json.dumps(doc))

    def other_key():
        doc = json.loads(man(ea).read_text())
        doc["key"] = "0123456789abcdef"
        man(ea).write_text(json.dumps(doc))

    for case in (foreign_bytes, foreign_pair, no_manifest, other_versions, other_key):
        restore()
        case()
        caplog.clear()
        m = load(a)
        assert m.n_elements == len(SMALL), case.__name__
        assert np.abs(m.muscle_lengths() - La).max() <= 1e-12, case.__name__
        (line,) = said(caplog)
        assert line.startswith(f"musclefit: cached model build {ea.name} was damaged (") and line.endswith("rebuilt")
        assert entry_is_good(ea, **FUNCS) and entry_is_good(eb, **FUNCS), case.__name__


# --------------------------------------------------------------------------- unwritable folders
def make_read_only(folder: Path, monkeypatch) -> None:
    """Make ``folder`` read-only; where the permission is not enforced (root), refuse writes
    into it the way a read-only folder does."""
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o555)
    if not os.access(folder, os.W_OK):
        return
    real_open, real_mkdir = os.open, os.mkdir
    root = str(folder.resolve())

    def inside(p):
        return os.path.dirname(os.path.abspath(os.fspath(p))) == root

    def ro_open(p, flags, *a, **k):
        if flags & os.O_CREAT and inside(p):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(p))
        return real_open(p, flags, *a, **k)

    def ro_mkdir(p, *a, **k):
        if inside(p):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(p))
        return real_mkdir(p, *a, **k)

    monkeypatch.setattr(os, "open", ro_open)
    monkeypatch.setattr(os, "mkdir", ro_mkdir)


def test_a_read_only_cache_works_uncached_with_one_warning(tmp_path, own_cache, monkeypatch, caplog):
    a = write_model(tmp_path / "a.toml", SMALL[:3])
    La = load(a).muscle_lengths()
    before = {p.name: p.read_bytes() for p in own_cache.iterdir()}
    try:
        make_read_only(own_cache, monkeypatch)
        caplog.clear()
        assert np.array_equal(load(a).muscle_lengths(), La)  # a good entry is still read
        assert said(caplog) == []
        for i in range(3):  # builds it cannot store: one warning in all
            load(write_model(tmp_path / f"v{i}.toml", SMALL[:3], extra=f"# variant {i}\n"))
        (line,) = said(caplog)
        assert line.startswith(f"musclefit: cannot write the model cache in {own_cache.resolve()} (")
        assert "working without it" in line and "MUSCLEFIT_CACHE" in line
        assert {p.name: p.read_bytes() for p in own_cache.iterdir()} == before
    finally:
        own_cache.chmod(0o755)


def test_a_cache_folder_that_cannot_exist_is_one_warning_for_the_commands(tmp_path):
    """``musclefit models`` and ``musclefit solve`` with MUSCLEFIT_CACHE below a file (no
    folder can be made there, not even by root): exit 0, one warning line, no traceback."""
    (tmp_path / "afile").write_text("not a folder")
    env = child_env(tmp_path / "afile" / "cache")
    r = subprocess.run([sys.executable, "-m", "musclefit.cli", "models", "das4_shoulder"], capture_output=True,
                       text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "elements: 103" in r.stdout
    assert r.stderr.strip().splitlines() == [s for s in r.stderr.strip().splitlines()
                                             if s.startswith("musclefit: cannot write the model cache")]
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    motion = tmp_path / "short.csv"
    lines = (REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv").read_text().splitlines()
    first = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    motion.write_text("\n".join(lines[:first + 11]) + "\n")
    r = subprocess.run([sys.executable, "-m", "musclefit.cli", "solve", str(motion), "-o", str(tmp_path / "o.csv")],
                       capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    (line,) = [s for s in r.stderr.splitlines() if s.startswith("musclefit:")]
    assert line.startswith("musclefit: cannot write the model cache")
    assert (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("failure", ["ENOSPC entry", "ENOSPC manifest", "CasADi", "interrupt"])
def test_a_full_cache_or_a_failing_serialiser_leaves_nothing_behind(failure, tmp_path, own_cache, monkeypatch,
                                                                    caplog):
    a = write_model(tmp_path / "a.toml", SMALL[:3])
    L0 = mm.load_model(a, cache=False).muscle_lengths()
    own_cache.mkdir()
    (own_cache / "user-notes.txt").write_text("not ours")
    calls = []
    real_write = mc._write_file

    def full(fh, data):
        calls.append(len(data))
        if failure == "ENOSPC entry" or len(calls) % 2 == 0:  # an entry, then its manifest
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_write(fh, data)

    def casadi_refuses(funcs, names):
        raise RuntimeError(".../serializer.cpp:123: Serialization failed")

    def interrupted(fh, data):
        fh.write(data[:100])
        raise KeyboardInterrupt

    if failure.startswith("ENOSPC"):
        monkeypatch.setattr(mc, "_write_file", full)
    elif failure == "CasADi":
        monkeypatch.setattr(mc, "serialise_functions", casadi_refuses)
    else:
        monkeypatch.setattr(mc, "_write_file", interrupted)
        with pytest.raises(KeyboardInterrupt):
            load(a)
        assert sorted(p.name for p in own_cache.iterdir()) == ["user-notes.txt"]
        return
    for _ in range(2):
        m = load(a)
        assert np.array_equal(m.muscle_lengths(), L0)
    (line,) = said(caplog)
    why = os.strerror(errno.ENOSPC) if failure.startswith("ENOSPC") else "Serialization failed"
    assert line.startswith("musclefit: cannot write the model cache") and why in line
    assert sorted(p.name for p in own_cache.iterdir()) == ["user-notes.txt"]  # no temporaries, no half entry


def test_leftovers_of_dead_processes_are_removed_by_the_next_run(tmp_path, own_cache):
    a = write_model(tmp_path / "a.toml", SMALL[:3])
    load(a)
    (entry,) = entries(own_cache)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    me, host = os.getpid(), mc._HOST
    name = entry.name
    hour_ago = entry.stat().st_mtime - 2 * mc.LEFTOVER_AGE_S
    made = {
        f"{name}.{host}-{dead}-0123456789ab.tmp": False,  # its writer is gone
        f"{name}.json.{host}-{dead}-0123456789ab.tmp": False,
        f"{name}.{host}-{me}-0123456789ab.tmp": True,  # a writer still at work
        f"{name}.0badc0de-{me}-0123456789ab.tmp": True,  # another machine's, recent
        f"{name}.0badc0de-1-0123456789ab.tmp": "old",  # another machine's, hours old
        f"x-{'ab' * 8}.casadi": "old",  # an entry never committed, hours old
        f"y-{'cd' * 8}.casadi": True,  # one being committed now
        f"z-{'ef' * 8}.casadi.json": False,  # a manifest whose entry is gone
        "user-notes.txt": True, "other.casadi": True, "q.0badc0de-1-0123456789ab.tmp": "old",  # not ours
    }
    for n, keep in made.items():
        p = own_cache / n
        p.write_text("x")
        if keep == "old":
            os.utime(p, (hour_ago, hour_ago))
    workdir = own_cache / f"{name[:-len('.casadi')]}-geometry-O2.so.{host}-{dead}-0123456789ab.tmpdir"
    workdir.mkdir()
    (workdir / "geometry.c").write_text("int x;")
    load(write_model(tmp_path / "b.toml", SMALL[:2]))  # the next run
    left = {p.name for p in own_cache.iterdir()}
    for n, keep in made.items():
        assert (n in left) == (keep is True or n.startswith(("q.", "other", "user"))), n
    assert not workdir.exists()
    assert entry.exists()


# --------------------------------------------------------------------------- names and eviction
@pytest.mark.parametrize("name", ["../../x", "ABSOLUTE", "..", "a/../../b" + "x" * 300, "Schulter-ü\\..\\y"],
                         ids=["parent", "absolute", "dotdot", "long", "backslash"])
def test_a_hostile_model_name_writes_and_deletes_only_inside_the_cache(name, tmp_path, monkeypatch):
    cache = tmp_path / "a" / "b" / "cache"
    monkeypatch.setenv("MUSCLEFIT_CACHE", str(cache))
    if name == "ABSOLUTE":
        name = str(tmp_path / "outside" / "x")
    decoys = [tmp_path / "x-0123456789abcdef.casadi", tmp_path / "a" / "x-0123456789abcdef.casadi",
              tmp_path / "outside" / "x-0123456789abcdef.casadi"]
    for d in decoys:
        d.parent.mkdir(parents=True, exist_ok=True)
        d.write_text("someone else's")
    models = [write_model(tmp_path / "models" / f"m{i}.toml", SMALL[:2], name=name, extra=f"# {i}\n")
              for i in range(5)]
    before = files_under(tmp_path)
    for m in models:  # five builds of one name: pruning runs
        assert load(m).name == name
    new = {p.resolve() for p in files_under(tmp_path) - before}
    inside = cache.resolve()
    assert new and all(p == inside or inside in p.parents or p in inside.parents for p in new), new
    assert all(d.exists() for d in decoys)
    for p in cache.iterdir():
        assert mc._NAME_RE.fullmatch(p.name), p.name
        assert ".." not in p.name and len(p.name) < 120


def test_variants_of_one_name_never_evict_the_default_model(tmp_path, own_cache, caplog):
    default = load("das4_shoulder", compiled=False)
    folder = mc.CacheFolder(own_cache)
    (dentry,) = entries(own_cache)
    # a stand-in for its compiled library (never loaded here: only its survival is checked)
    lib = folder.entry("das4_shoulder", default.cache_key, f"-geometry{mm.COMPILE_OPT}.so")
    assert folder.store(lib, lambda: b"\x7fELF stand-in", {"kind": "geometry", "key": default.cache_key,
                                                           "compile_opt": mm.COMPILE_OPT})
    guarded = {dentry, folder.manifest(dentry), lib, folder.manifest(lib)}
    # three variants named das4_shoulder, in three files
    for i, muscles in enumerate((SMALL[:2], SMALL[:3], SMALL[1:3])):
        load(write_model(tmp_path / f"variant{i}.toml", muscles))
    # and one file edited five times: its three most recent builds are kept
    edited = tmp_path / "edited.toml"
    keys = []
    for i in range(5):
        write_model(edited, SMALL[:2], extra=f"# edit {i}\n")
        keys.append(load(edited).cache_key)
    assert all(p.exists() for p in guarded)
    have = {key_of(e) for e in entries(own_cache)}
    assert set(keys[-3:]) <= have and not set(keys[:2]) & have
    assert len(have) == 1 + 3 + 3
    # a model file that is gone takes its builds with it on the next write
    # (the file name, not the path: pytest's folder for this test has "variant" in its name too)
    gone = key_of(next(e for e in entries(own_cache) if Path(json.loads(
        folder.manifest(e).read_text())["model_path"]).name.startswith("variant")))
    for i in range(3):
        (tmp_path / f"variant{i}.toml").unlink()
    load(write_model(tmp_path / "another.toml", SMALL[:1]))
    have = {key_of(e) for e in entries(own_cache)}
    assert gone not in have and all(p.exists() for p in guarded)
    assert said(caplog) == []


def test_a_copy_of_the_default_model_sharing_its_build_does_not_evict_it(tmp_path, own_cache):
    """Same bytes, same build: the copy's edits must not evict the build the default uses."""
    copy = tmp_path / "copy.toml"
    shutil.copyfile(DAS4, copy)
    shared = load(copy, compiled=False).cache_key  # written with the copy as its model file
    assert load("das4_shoulder", compiled=False).cache_key == shared
    for i in range(4):
        write_model(copy, SMALL[:2], extra=f"# {i}\n")
        load(copy)
    assert shared in {key_of(e) for e in entries(own_cache)}


def test_at_most_max_builds_are_kept(tmp_path, own_cache, monkeypatch):
    monkeypatch.setattr(mc, "MAX_BUILDS", 3)
    keys = [load(write_model(tmp_path / f"m{i}.toml", SMALL[:1], extra=f"# {i}\n")).cache_key for i in range(5)]
    assert {key_of(e) for e in entries(own_cache)} == set(keys[-3:])


# --------------------------------------------------------------------------- compiled libraries
def _store_library(cache: Path, key: str, data: bytes, label: str = "das4_shoulder") -> Path:
    folder = mc.CacheFolder(cache)
    lib = folder.entry(label, key, f"-geometry{mm.COMPILE_OPT}.so")
    assert folder.store(lib, lambda: data, {"kind": "geometry", "key": key, "compile_opt": mm.COMPILE_OPT})
    return lib


def test_a_damaged_library_is_never_handed_to_the_loader(tmp_path, own_cache, monkeypatch, caplog):
    a = write_model(tmp_path / "a.toml", SMALL[:3])
    m = load(a)
    import casadi

    from musclefit.model import native

    def never(*args, **kw):
        raise AssertionError(f"a damaged library reached the loader: {args}")

    monkeypatch.setattr(casadi, "external", never)
    monkeypatch.setattr(native, "NativeGeometry", never)
    for how in ("truncated", "flipped", "no manifest"):
        lib = _store_library(own_cache, m.cache_key, bytes(range(256)) * 64)
        if how == "truncated":
            truncate(lib, 1000)
        elif how == "flipped":
            flip(lib, 5000, 0x20)
        else:
            mc.CacheFolder.manifest(lib).unlink()
        caplog.clear()
        again = load(a)
        assert not again.evaluator.compiled
        (line,) = said(caplog)
        assert line.startswith(f"musclefit: compiled geometry library {lib.name} was damaged (")
        assert "using the interpreted geometry" in line
        assert not lib.exists() and not mc.CacheFolder.manifest(lib).exists()


def test_a_vouched_library_that_does_not_load_is_removed(tmp_path, own_cache, caplog):
    """Not a shared library at all, and (with a C compiler) one without the geometry."""
    a = write_model(tmp_path / "a.toml", SMALL[:3])
    key = load(a).cache_key
    fakes = [b"not an ELF file"]
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc:
        (tmp_path / "x.c").write_text("int not_geometry(void) { return 1; }\n")
        subprocess.run([cc, "-shared", "-fPIC", str(tmp_path / "x.c"), "-o", str(tmp_path / "x.so")], check=True)
        fakes.append((tmp_path / "x.so").read_bytes())
    for data in fakes:
        lib = _store_library(own_cache, key, data)
        caplog.clear()
        m = load(a)
        assert not m.evaluator.compiled
        (line,) = said(caplog)
        assert "cannot be loaded" in line and not lib.exists()


@pytest.fixture(scope="module")
def tiny_compiled(tmp_path_factory):
    """A 2-element model with its geometry compiled by a child: (model, cache, lengths)."""
    if not (shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")):
        pytest.skip("no C compiler")
    d = tmp_path_factory.mktemp("tiny")
    model = write_model(d / "tiny.toml", TINY)
    r = run_child(d / "cache", model, "true")
    assert r["rc"] == 0 and r["native"] and not r["said"], r["stderr"]
    return model, d / "cache", r["L"]


def library_campaign(model, clean, L0, work: Path, compiled: str = "none"):
    (lib,) = entries(clean, "*.so")
    size = lib.stat().st_size
    cases = {"truncated": lambda f: truncate(f, size // 3), "flipped": lambda f: flip(f, size // 2, 0xFF),
             "flipped header": lambda f: flip(f, 20, 0x01)}
    bad = []
    for i, (what, damage) in enumerate(cases.items()):
        folder = copy_cache(clean, work / f"lib{i}")
        damage(folder / lib.name)
        r = run_child(folder, model, compiled)
        ok = (r["rc"] == 0 and len(r["said"]) == 1
              and f"compiled geometry library {lib.name} was damaged" in r["said"][0]
              and np.abs(r["L"] - L0).max() <= 1e-12)
        if compiled == "none":
            ok = ok and r["native"] is False and not (folder / lib.name).exists()
        else:
            ok = ok and r["native"] is True and entry_is_good(folder / lib.name, kind="geometry")
        if not ok:
            bad.append(f"{what}: exit {r['rc']}, said {r['said']}, native {r['native']}: {r['stderr'][-300:]}")
    return bad


def test_a_damaged_compiled_library_falls_back_to_the_interpreted_geometry(tiny_compiled, tmp_path):
    bad = library_campaign(*tiny_compiled, tmp_path)
    assert not bad, "\n".join(bad)


def test_a_damaged_compiled_library_is_compiled_again_when_asked(tiny_compiled, tmp_path):
    model, clean, L0 = tiny_compiled
    folder = copy_cache(clean, tmp_path / "c")
    (lib,) = entries(folder, "*.so")
    truncate(lib, 100)
    r = run_child(folder, model, "true")
    assert r["rc"] == 0 and r["native"] is True, r["stderr"]
    (line,) = r["said"]
    assert "was damaged" in line and "compiling it again" in line
    assert entry_is_good(lib, kind="geometry")
    assert not [p for p in folder.iterdir() if p.name.endswith((".tmp", ".tmpdir"))]


def test_a_library_of_another_model_under_a_forged_manifest_is_refused(tiny_compiled, tmp_path):
    """The shape check of the ctypes loader: a library whose outputs are not this model's."""
    tiny, clean, _ = tiny_compiled
    (lib,) = entries(clean, "*.so")
    small = write_model(tmp_path / "small.toml", SMALL[:3])
    cache = tmp_path / "cache"
    r = run_child(cache, small, "false")
    assert r["rc"] == 0
    key = key_of(entries(cache)[0])
    forged = _store_library(cache, key, lib.read_bytes())
    r2 = run_child(cache, small)
    assert r2["rc"] == 0, r2["stderr"]
    assert r2["native"] is False and np.array_equal(r2["L"], r["L"])
    (line,) = r2["said"]
    assert "cannot be loaded" in line and "another model" in line
    assert not forged.exists()


@pytest.fixture(scope="module")
def das4_compiled(das4_compiled_cache, tmp_path_factory):
    import shutil

    d = tmp_path_factory.mktemp("das4c")
    shutil.copytree(das4_compiled_cache, d / "cache")  # the session's compile (conftest), loaded in a child
    r = run_child(d / "cache", "das4_shoulder", "true", timeout=1200)
    assert r["rc"] == 0 and r["native"] and not r["said"], r["stderr"]
    return "das4_shoulder", d / "cache", r["L"]


@pytest.mark.slow
def test_a_damaged_default_library_falls_back_to_the_interpreted_geometry(das4_compiled, tmp_path):
    """The full DAS4 library (1.4 MB): a truncated copy gave a bus error before the check."""
    bad = library_campaign(*das4_compiled, tmp_path)
    assert not bad, "\n".join(bad)


def test_the_geometry_function_is_read_from_the_cache_only_when_asked_for(tmp_path):
    """A cached build leaves the large ``geometry`` function packed until first use (a run
    on the compiled geometry never needs it); unpacked, it gives the fresh build's numbers;
    bytes CasADi then refuses are rebuilt with one warning, not a crash mid-run."""
    from musclefit.model.shoulder import ModelFunctions

    model = write_model(tmp_path / "small.toml", SMALL)
    fresh = load(model, compiled=False)
    q = fresh.reference_coordinates()
    L_fresh = fresh.muscle_lengths(q)
    cached = load(model, compiled=False)
    assert cached.build_time < fresh.build_time
    assert not dict.__contains__(cached.functions, "geometry")        # still packed
    R = cached.orientations(q)
    from musclefit.kinematics import isb_axes

    _ = cached.functions["frame_data"], R, isb_axes(cached)             # nor do the ISB axes
    assert not dict.__contains__(cached.functions, "geometry")
    np.testing.assert_array_equal(cached.muscle_lengths(q), L_fresh)    # unpacked on first use
    assert dict.__contains__(cached.functions, "geometry")

    def refused():
        raise RuntimeError("Deserialization error")
    f = ModelFunctions({"orientations": fresh.functions["orientations"]}, {"geometry": refused},
                       rebuild=lambda: {"geometry": fresh.functions["geometry"]})
    with pytest.warns(UserWarning, match="'geometry' could not be read .*rebuilt"):
        g = f["geometry"]
    assert g is fresh.functions["geometry"] and f["geometry"] is g


def test_a_killed_compiler_is_one_clear_error_and_stores_nothing(tmp_path, own_cache, monkeypatch):
    """A compiler stopped by a signal (killed, out of memory): load_model(compiled=True) says
    so, with what to do; it is not run again without its flags (which would cache a slower
    library under the same tag), and no library or temporary is left in the cache."""
    calls = tmp_path / "calls"
    cc = tmp_path / "cc"
    cc.write_text(f'#!/bin/sh\necho "$@" >> {calls}\nkill -9 $$\n')
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    model = write_model(tmp_path / "tiny.toml", TINY)
    with pytest.raises(mm.ModelFileError) as e:
        load(model, compiled=True)
    msg = str(e.value)
    assert "compiling the geometry of" in msg and "stopped by signal 9" in msg and "musclefit compile" in msg
    assert len(calls.read_text().splitlines()) == 1
    assert not entries(own_cache, "*.so") and not [p for p in own_cache.iterdir() if p.name.endswith(".tmpdir")]
