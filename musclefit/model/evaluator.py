"""Model and data apart: a model is immutable data (its specification and CasADi
functions); what evaluating it many times keeps lives here, in an explicit
:class:`Evaluator`.

An evaluator holds, for one model,

- the compiled geometry, when the cache has one: the external CasADi function
  (``fast``) and the ctypes library that evaluates it frame by frame straight into numpy
  (``native``, :class:`musclefit.model.native.NativeGeometry`);
- the CasADi ``map`` of a function over N frames, built once per size (building one costs
  about 0.1 ms a frame), and other per-model helpers (the IK chain), by key.

:func:`evaluator_of` gives a model's evaluator (made on first use, kept as long as the
model lives); :func:`musclefit.load_model` attaches the compiled geometry to it. Nothing
here changes what the model computes: two evaluators of one model give the same numbers.
"""
from __future__ import annotations

import threading
import weakref
from typing import Any, Callable

_EVALUATORS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


class Evaluator:
    """The evaluation state of one model (see the module docstring)."""

    def __init__(self, fast=None, native=None):
        self.fast = fast  # casadi.Function (external, compiled) or None
        self.native = native  # NativeGeometry or None
        self._cache: dict = {}

    @property
    def compiled(self) -> bool:
        """The compiled geometry library is loaded."""
        return self.native is not None

    def cached(self, key, build: Callable[[], Any]):
        """The value kept under ``key``, built by ``build()`` the first time."""
        v = self._cache.get(key)
        if v is None:
            v = build()
            self._cache[key] = v
        return v

    def __repr__(self) -> str:
        return f"<Evaluator: {'compiled' if self.compiled else 'interpreted'} geometry, {len(self._cache)} cached maps>"


def evaluator_of(model) -> Evaluator:
    """The :class:`Evaluator` of ``model`` (made on first use)."""
    with _LOCK:
        ev = _EVALUATORS.get(model)
        if ev is None:
            ev = Evaluator()
            _EVALUATORS[model] = ev
        return ev


def attach_compiled(model, fast, native) -> None:
    """Give ``model``'s evaluator the compiled geometry (``load_model``)."""
    ev = evaluator_of(model)
    ev.fast, ev.native = fast, native
