"""Shoulder models: file format, converter from OpenSim, and the symbolic CasADi model.

``load_model(name_or_path)`` is the front door. Built models are cached twice: in the
process (same file, same options -> the same object) and on disk (CasADi's own
serialisation of the built functions, and the compiled geometry if asked for, keyed by a
hash of the model file's bytes, the element set, the musclefit and CasADi versions and the
model-building code, so a changed model file rebuilds). Every disk entry is checked against
its manifest before it is loaded; see :mod:`musclefit.model.cache`.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from ..errors import ModelFileError
from . import cache as _cache
from .spec import ModelSpec, load_spec, with_specific_tension, write_spec  # noqa: F401

DATASETS = Path(__file__).resolve().parents[2] / "datasets" / "models"
PACKAGE_DATA = Path(__file__).resolve().parents[1] / "data"
DEFAULT_MODEL = "das4_shoulder"
_MEMO: dict = {}


def model_search_path() -> list[Path]:
    return [PACKAGE_DATA, DATASETS]


#: OpenSim models shipped with musclefit, read from their .osim files (:mod:`.osim_shoulder`)
OSIM_MODELS = {"seth2019": Path(__file__).resolve().parents[2] / "datasets" / "sources" / "seth2019" / "models"
               / "seth2019_TSM_subject_noWeight.osim"}


def available_models() -> dict[str, Path]:
    """Model names shipped with musclefit and where their files are."""
    out = {}
    for d in model_search_path():
        if d.is_dir():
            for p in sorted(d.glob("*.toml")):
                out.setdefault(p.stem, p)
    for k, p in OSIM_MODELS.items():
        if p.is_file():
            out.setdefault(k, p)
    return out


def resolve_model(name_or_path: str | os.PathLike | None) -> Path:
    if name_or_path is None:
        name_or_path = DEFAULT_MODEL
    p = Path(name_or_path)
    if p.suffix in (".toml", ".osim") or p.exists():
        if not p.exists():
            raise ModelFileError(f"{p}: no such model file")
        if p.is_dir():
            raise ModelFileError(f"{p}: is a folder; give a model file (.toml) or a model name "
                                 f"({', '.join(available_models())})")
        return p
    models = available_models()
    if str(name_or_path) in models:
        return models[str(name_or_path)]
    raise ModelFileError(f"unknown model {str(name_or_path)!r}: give a model file path or one of "
                         f"{', '.join(models) or '(none found)'}")


def cache_dir() -> Path:
    """The model cache folder: ``$MUSCLEFIT_CACHE``, else ``$XDG_CACHE_HOME/musclefit``, else
    ``~/.cache/musclefit`` (created on the first write; see :mod:`musclefit.model.cache`)."""
    d = os.environ.get("MUSCLEFIT_CACHE")
    if d:
        return Path(d)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "musclefit"


def load_model(name_or_path: str | os.PathLike | None = None, *, elements: str = "all",
               specific_tension: float | None = None, cache: bool = True, compiled: bool | None = None,
               cylinder_method: str = "exact"):
    """Load a shoulder model and build (or fetch from the cache) its CasADi functions.

    Parameters
    ----------
    name_or_path : str or path, optional
        A shipped model name (``"das4_shoulder"``, the default; ``"das4_shoulder_osim"`` for
        the source file's own muscle parameters) or the path of a musclefit model file.
    elements : {"all", "shoulder"}
        ``"all"``: the 17 muscle parts of seed 001 plus biceps heads and triceps long head
        (103 elements in DAS4); ``"shoulder"``: without the arm muscles (96).
    specific_tension : float, optional
        N/cm^2; sets F0 = PCSA * specific_tension (``barrientos2005`` models only; default
        the file's, 30).
    cache : bool
        Use the on-disk cache of built functions (folder :func:`cache_dir`, or the
        ``MUSCLEFIT_CACHE`` environment variable). Each entry is checked against its
        manifest (SHA-256, build key, musclefit and CasADi versions) before CasADi reads it;
        a damaged one is rebuilt with one warning line, and a folder that cannot be written
        costs one warning and a build on every run.
    cylinder_method : {"exact", "opensim"}
        Cylinder wrapping along the taut helix (default) or as OpenSim 4 does it with one
        wrap on a path (for cross-checks against OpenSim).
    compiled : bool or None
        The ``geometry`` function compiled to machine code (CasADi C code generation and the
        system C compiler; 5 times faster per frame, about a minute to compile once per model
        and musclefit version, then cached). None (default): use a compiled library when the
        cache has one, never compile; True: compile when missing; False: never use one.
        A library is loaded only after it matches its manifest; a damaged one is deleted
        with one warning line (and compiled again only when True).

    Returns
    -------
    ShoulderModel
    """
    from .shoulder import ModelFunctions, ShoulderModel, build_functions, spec_hash

    path = resolve_model(name_or_path)
    if cylinder_method not in ("exact", "opensim"):
        raise ModelFileError(f"cylinder_method {cylinder_method!r} is not 'exact' or 'opensim'")
    if path.suffix.lower() == ".osim":
        return _osim_model(path, elements, specific_tension, cylinder_method)
    key = spec_hash(str(path), elements, cylinder_method)
    memo_key = (key, specific_tension, compiled)
    if memo_key in _MEMO:
        return _MEMO[memo_key]
    spec = load_spec(path)
    if specific_tension is not None:
        spec = with_specific_tension(spec, specific_tension)
    if elements not in ("all", "shoulder"):
        raise ModelFileError(f"{path}: element set {elements!r} is not 'all' or 'shoulder'")
    muscles = tuple(m for m in spec.muscles if elements == "all" or not m.arm_muscle)
    from .memory import check_memory  # issue 13: refuse a model the machine cannot hold, before building it
    check_memory(spec, muscles, path=str(path))
    t0 = time.perf_counter()
    funcs = None
    names = ("orientations", "geometry")
    folder = _cache.CacheFolder(cache_dir())
    label = _cache.label(spec.name)
    entry = folder.entry(label, key, ".casadi")
    if cache:
        folder.clean_leftovers()
        data, reason = folder.read(entry, {"kind": "functions", "key": key})
        if data is not None:
            try:
                eager, lazy = _cache.deserialise_functions(data, names, lazy=("geometry",))
                funcs = ModelFunctions(eager, lazy, rebuild=lambda: build_functions(spec, muscles, cylinder_method))
            except Exception as e:  # checked bytes CasADi still refuses (a CasADi bug): never use them
                folder.discard(entry)
                reason = f"CasADi cannot read it: {_last_line(e)}"
        if reason:
            _cache.warn(f"musclefit: cached model build {entry.name} was damaged ({reason}); rebuilt")
    if funcs is None:
        funcs = build_functions(spec, muscles, cylinder_method)
        if cache:
            fields = {"kind": "functions", "key": key, "model_path": str(path.resolve()), "model_name": spec.name,
                      "elements": elements, "cylinder_method": cylinder_method}
            if folder.store(entry, lambda: _cache.serialise_functions(funcs, names), fields):
                folder.prune(current=key, protected=_default_model_keys())
    if compiled is not False:
        fast = _compiled_geometry(folder, spec, path, label, key, lambda: funcs["geometry"], len(muscles),
                                  build=bool(compiled),
                                  background=(compiled is None and cache and cylinder_method == "exact"
                                              and specific_tension is None, elements))
    funcs.spec = spec
    model = ShoulderModel(spec=spec, muscles=muscles, functions=funcs, build_time=time.perf_counter() - t0,
                          cache_key=key)
    if compiled is not False and fast is not None:
        from .evaluator import attach_compiled

        attach_compiled(model, *fast)
    _MEMO[memo_key] = model
    return model


# Measured on the DAS4 geometry (2.5 MB of C): -O2 evaluates 18 % faster than -O1 (0.084
# against 0.103 ms a frame) for 1.4 times the compile time (45 against 33 s of CPU).
#
# The C is generated from the geometry with common subexpressions merged (CasADi's ``cse``:
# 75,847 instead of 101,581 instructions on DAS4, the same operations on the same numbers,
# so the results are bit-identical), and compiled with ``-fno-semantic-interposition``:
# CasADi's helpers (``casadi_sq``, 9,500 calls in DAS4's geometry) are exported functions,
# which in a ``-fPIC`` library the compiler may not inline (each one a call through the
# PLT); ``-fno-math-errno`` lets ``sqrt`` be the processor's instruction (errno is not
# read). Neither changes a value. Side by side on ABD01 and ABD21: 0.116 and 0.115 ms a
# frame against 0.188 and 0.184 for the plain -O2 library, and 60 instead of 76 s to compile.
#: The tag of the compiled library's name and manifest (``-geometry<tag>.so``): a library of
#: another tag is stale and is compiled again (it is removed when its replacement is stored).
COMPILE_OPT = "-O2n"
#: The C compiler's flags for the geometry library.
COMPILE_FLAGS = ("-O2", "-fno-semantic-interposition", "-fno-math-errno")


def _osim_model(path: Path, elements: str, specific_tension, cylinder_method: str):
    """An OpenSim model read from its file (:func:`musclefit.model.osim_shoulder.load_osim_model`),
    kept per file content in the process (built in seconds: no disk cache)."""
    import hashlib

    from .osim_shoulder import load_osim_model

    if elements != "all":
        raise ModelFileError(f"{path}: element set {elements!r}: a model read from an .osim file has all its muscles "
                             "(the element sets are musclefit model files')")
    if specific_tension is not None:
        raise ModelFileError(f"{path}: specific_tension sets F0 of barrientos2005 model files; an .osim model keeps "
                             "its own F0")
    key = ("osim", hashlib.sha256(path.read_bytes()).hexdigest(), cylinder_method)
    if key not in _MEMO:
        _MEMO[key] = load_osim_model(path, cylinder_method=cylinder_method)
    return _MEMO[key]


def _last_line(e: BaseException) -> str:
    """The last line of an exception's message (CasADi's are long C++ traces)."""
    lines = str(e).strip().splitlines()
    return lines[-1].strip() if lines else type(e).__name__


def _default_model_keys() -> set[str]:
    """Build keys of the shipped default model's current builds (never evicted by others)."""
    from .shoulder import spec_hash

    try:
        p = str(resolve_model(DEFAULT_MODEL))
        return {spec_hash(p, e, c) for e in ("all", "shoulder") for c in ("exact", "opensim")}
    except (OSError, ModelFileError):
        return set()


def _load_library(lib: Path, n_elements: int):
    """``casadi.external`` and the ctypes evaluator of compiled library ``lib`` (checked)."""
    import casadi as ca

    from .native import NativeGeometry

    native = NativeGeometry(lib, n_elements)  # checks the library's shapes before CasADi calls it
    return ca.external("geometry", str(lib)), native


def _compiled_geometry(folder, spec, path: Path, label: str, key: str, geometry, n_elements: int, build: bool,
                       background=(False, "all")):
    """The compiled geometry of this model build, ``(casadi.Function, NativeGeometry)``, or None.

    ``geometry``: a function giving the CasADi geometry (called only to compile it).

    A library in the cache is loaded only after its bytes match its manifest; a bad one is
    deleted (the interpreted geometry is used, or, when ``build``, it is compiled again).
    Without a library: compiled when ``build``, else None, and, when ``background[0]``, a
    compile started in a background process (:mod:`musclefit.model.background`) so that
    the next run is fast: this run does not wait for it.
    """
    lib = folder.entry(label, key, f"-geometry{COMPILE_OPT}.so")
    expect = {"kind": "geometry", "key": key, "compile_opt": COMPILE_OPT}
    data, reason = folder.read(lib, expect)
    if data is not None:
        try:
            return _load_library(lib, n_elements)
        except (OSError, RuntimeError, ValueError, AttributeError) as e:  # AttributeError: a missing symbol
            folder.discard(lib)
            reason = f"it cannot be loaded: {_last_line(e)}"
    if reason:
        _cache.warn(f"musclefit: compiled geometry library {lib.name} was damaged ({reason}); removed, "
                    + ("compiling it again" if build else
                       "using the interpreted geometry ('musclefit compile' compiles it again)"))
    if not build:
        if background[0]:
            from .background import start_background_compile

            start_background_compile(folder, lib, path, background[1], n_elements)
        return None
    return _compile_geometry(folder, spec, path, lib, key, geometry(), n_elements)


def _merged(geometry, dense: bool = False):
    """``geometry`` with its common subexpressions merged (CasADi's ``cse`` option), for code
    generation: the same function, evaluated by the same operations, with fewer of them;
    ``dense``: its outputs densified (structural zeros written as zeros)."""
    import casadi as ca

    if not geometry.is_a("SXFunction"):
        return geometry
    ins = geometry.sx_in()
    outs = geometry.call(ins)
    if dense:
        outs = [ca.densify(o) for o in outs]
    return ca.Function(geometry.name(), ins, outs, geometry.name_in(), geometry.name_out(), {"cse": True})


def _discard_other_tags(folder, lib: Path) -> None:
    """Remove the libraries of the same build compiled under another :data:`COMPILE_OPT` tag
    (an earlier musclefit's): the build's key does not change with the tag, so the cache's
    pruning would keep them."""
    stem = lib.name[: -len(f"-geometry{COMPILE_OPT}.so")]
    import glob

    for other in folder.root.glob(f"{glob.escape(stem)}-geometry-O*.so"):
        if other.name != lib.name and _cache._KIND_RE.fullmatch(other.name[len(stem):]):
            folder.discard(other)


#: What gcc and clang say when a signal stopped their compiler proper (cc1, the frontend),
#: as the out-of-memory killer does: the driver itself then exits with an error.
_STOPPED = ("signal terminated program", "due to signal", "unable to execute command")


def _run_compiler(cc: str, src: Path, out: Path):
    """``cc`` with :data:`COMPILE_FLAGS` on ``src``; a compiler that refuses them (one without
    the two ``-f`` flags: it exits with an error) is run again with plain ``-O2``: the same
    numbers, slower. A compile stopped by a signal (killed, out of memory: the driver, or its
    compiler proper as :data:`_STOPPED` says) is not run again without them: that would store
    a slower library under the same tag."""
    import subprocess

    r = subprocess.run([cc, *COMPILE_FLAGS, "-fPIC", "-shared", str(src), "-o", str(out)], capture_output=True,
                       text=True)
    if r.returncode > 0 and not any(w in (r.stderr or "") for w in _STOPPED):
        r = subprocess.run([cc, COMPILE_FLAGS[0], "-fPIC", "-shared", str(src), "-o", str(out)], capture_output=True,
                           text=True)
    return r


def _compile_geometry(folder, spec, path: Path, lib: Path, key: str, geometry, n_elements: int):
    """Compile ``geometry`` (and the model's ``frame_data``) to a shared library, store it as
    cache entry ``lib`` and load it."""
    import shutil

    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None:
        raise ModelFileError("compiling the model needs a C compiler (gcc or cc) on the PATH; "
                             "install one or load the model with compiled=False")
    import casadi as ca

    with folder.workdir(lib) as tmp:
        src = tmp / "geometry.c"
        cg = ca.CodeGenerator(str(src.name), {"with_header": False})
        cg.add(_merged(geometry))
        # the small per-frame function beside it (joint centres, contacts, inertias), outputs
        # dense: evaluated natively too (musclefit.model.native)
        from .shoulder import build_frame_data

        cg.add(_merged(build_frame_data(spec), dense=True))
        cwd = os.getcwd()
        try:
            os.chdir(tmp)  # CasADi writes the generated file into the current folder
            cg.generate()
        finally:
            os.chdir(cwd)
        out = tmp / "geometry.so"
        r = _run_compiler(cc, src, out)
        if r.returncode != 0:
            how = (f"the compiler was stopped by signal {-r.returncode}" if r.returncode < 0
                   else f"the compiler exited with {r.returncode}")
            raise ModelFileError(f"compiling the geometry of {spec.path} failed ({how}; 'musclefit compile' tries "
                                 f"again): {(r.stderr or '')[-2000:]}")
        data = out.read_bytes()
        fields = {"kind": "geometry", "key": key, "compile_opt": COMPILE_OPT, "model_path": str(path.resolve()),
                  "model_name": spec.name}
        if folder.store(lib, lambda: data, fields):
            _discard_other_tags(folder, lib)
            return _load_library(lib, n_elements)
        # the cache cannot keep it: load it from the work folder, which is then removed (a
        # loaded library stays mapped after its file is deleted)
        return _load_library(out, n_elements)
