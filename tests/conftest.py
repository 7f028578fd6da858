"""Fixtures: paths of the shipped source models (datasets/sources) and the default model."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

# No background compile of the model geometry from the tests' model loads (one test turns
# it on, in its own cache): a compile in the background would compete for the cores and
# write into caches the fault-injection tests inspect.
os.environ["MUSCLEFIT_BACKGROUND_COMPILE"] = "0"

REPO = Path(__file__).resolve().parents[1]
from musclefit.sources import DAS4_OSIM as DAS4, SETH_OSIM as SETH  # noqa: E402,F401  (shipped in datasets/sources; SETH imported by tests)


@pytest.fixture(scope="session")
def das4_osim():
    from musclefit.osim import read_osim

    return read_osim(DAS4)


@pytest.fixture(scope="session")
def model():
    from musclefit import load_model

    return load_model("das4_shoulder")


@pytest.fixture(scope="session")
def model96():
    from musclefit import load_model

    return load_model("das4_shoulder", elements="shoulder")


@pytest.fixture(scope="session")
def das4_compiled_cache(tmp_path_factory):
    """A model cache folder holding DAS4's compiled geometry, compiled once for the session
    (about a minute of the system compiler): tests that need the library copy this folder
    (``shutil.copytree``) instead of compiling it again. The compile itself is what
    ``tests/test_model_background.py`` and this fixture exercise."""
    import musclefit.model as mm

    cache = tmp_path_factory.mktemp("das4_compiled") / "cache"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MUSCLEFIT_CACHE", str(cache))
        mp.setattr(mm, "_MEMO", {})
        model = mm.load_model("das4_shoulder", compiled=True)
        assert model.evaluator.compiled and list(cache.glob("*-geometry*.so"))
    return cache
