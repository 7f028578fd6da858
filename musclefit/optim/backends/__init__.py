"""Registry of solver backends, imported lazily.

Protocol. Each backend is a module exposing

``build(std, criterion, options) -> compiled``, ``compiled.solve(std, warm) -> RawResult``
    The per-frame solver. ``std`` is a :class:`~musclefit.optim.criteria.StandardForm`
    (it carries the criterion's ``c, d, power, kind`` and, for the min-max kind, ``e, f``:
    a backend branches on these, never on criterion names); the compiled object depends
    only on the problem structure and is re-used for every frame of that structure.
``solve_many(batch, criterion, options, warm) -> RawBatch | None`` (optional)
    Batching: set up N frames of one structure
    (:class:`~musclefit.optim.problem.ProblemBatch`) at once, update and solve per frame,
    warm-started from the previous frame. Returns None to decline (a criterion kind or a
    structure it does not batch); every frame it does not mark ``"optimal"``, and every
    answer that fails the front door's :func:`~musclefit.optim.verify`, is solved again
    through the per-frame :class:`~musclefit.optim.Solver`. Called only through
    :func:`musclefit.optim.solve_many`.

Status codes of the underlying solver are mapped to ``"optimal" | "infeasible" |
"failed"`` through an explicit table in each module (``STATUS``). A backend declares the
criterion *kinds* it takes (:data:`~musclefit.optim.criteria.KINDS`), not criterion names:
its ``criteria`` are derived from the criterion registry, so a new criterion of a known
kind reaches every backend that takes the kind. :func:`register_backend` adds a backend.

==============  ===========================  ======================  ==================  =========
name            library                      kinds                   cone                batched
==============  ===========================  ======================  ==================  =========
clarabel        cvxpy + Clarabel             QP, LP+QP, SOCP         exact (SOC)         no
osqp            cvxpy + OSQP                 QP (*)                  inscribed polygon   no
ipopt           CasADi nlpsol + IPOPT        QP, LP+QP, SOCP         smooth (+)          no
daqp            DAQP on the reduced problem  QP, LP+QP (HiGHS LP),   inscribed polygon   all kinds
                                             SOCP (SQP on DAQP)
osqp_direct     osqp.OSQP + update()         QP                      inscribed polygon   no
==============  ===========================  ======================  ==================  =========

(+) ``||u||^2 <= w^2, w >= 0``. SOCP: the ``SOCP/power-cone`` kind (``activation3``).

(*) OSQP is not offered for ``minmax``: its ADMM did not solve the LP stage even of the
3-variable two-muscle example within 200000 iterations at eps 1e-5..1e-9 (measured,
status ``user_limit``); an LP stage solved loosely would make stage 2 infeasible or loose.

``auto_rank`` orders :func:`musclefit.optim.choose_backend` (daqp, clarabel, ipopt; the
OSQP backends are never chosen automatically) and ``fallback_rank`` the ``"auto"``
fallback (clarabel, ipopt, osqp).
"""
from __future__ import annotations

import functools
import importlib
import importlib.util
from dataclasses import dataclass, field

import numpy as np

from musclefit.errors import BackendError
from musclefit.optim.criteria import CONE, LP_QP, QP, criteria, get_criterion

__all__ = ["BackendInfo", "REGISTRY", "backends", "get_backend", "installed", "RawResult", "RawBatch",
           "register_backend", "choose_backend", "choose_fallback", "check_backend"]

_ALL_KINDS = frozenset({QP, LP_QP, CONE})


@functools.lru_cache(maxsize=None)
def _found(package: str) -> bool:
    """``package`` can be imported (asked once per process: the search costs ~0.2 ms a
    package, and the front door asks for every infeasible frame)."""
    return importlib.util.find_spec(package) is not None


@dataclass(frozen=True)
class BackendInfo:
    """What a backend is, what it needs and what it takes.

    ``kinds``: the criterion kinds it takes (``"QP"``, ``"LP+QP"``, ``"SOCP/power-cone"``);
    a criterion name may stand there too, for a backend that takes single criteria.
    ``module``: a module name in this package, or a full dotted path.
    """

    name: str
    module: str
    requires: tuple[str, ...]
    kinds: frozenset
    cone: str            # "exact", "smooth" or "polygon" (inscribed, n_facets option)
    extra: str           # what to install
    reserves_minmax: bool = True
    auto_rank: int | None = None      # order of choose_backend; None: never chosen by "auto"
    fallback_rank: int | None = None  # order of the "auto" fallback; None: never a fallback

    @property
    def installed(self) -> bool:
        return all(_found(r) for r in self.requires)

    def takes(self, criterion) -> bool:
        """True if the backend takes ``criterion`` (a name or a Criterion)."""
        c = criterion if not isinstance(criterion, str) else criteria.get(criterion)
        if c is None:
            return False
        return c.kind in self.kinds or c.name in self.kinds

    @property
    def criteria(self) -> frozenset:
        """Names of the registered criteria it takes (derived from ``kinds``)."""
        return frozenset(n for n, c in criteria.items() if self.takes(c))


REGISTRY: dict[str, BackendInfo] = {
    b.name: b for b in (
        BackendInfo("clarabel", "clarabel_", ("cvxpy", "clarabel"), _ALL_KINDS, "exact",
                    "pip install cvxpy clarabel", auto_rank=1, fallback_rank=0),
        BackendInfo("osqp", "osqp_", ("cvxpy", "osqp"), frozenset({QP}), "polygon",
                    "pip install cvxpy osqp", fallback_rank=2),
        BackendInfo("ipopt", "ipopt_", ("casadi",), _ALL_KINDS, "smooth",
                    "pip install casadi (IPOPT ships with it)", auto_rank=2, fallback_rank=1),
        BackendInfo("daqp", "daqp_", ("daqp", "highspy", "scipy"), frozenset({QP, LP_QP, CONE}), "polygon",
                    "pip install daqp highspy", reserves_minmax=False, auto_rank=0),
        BackendInfo("osqp_direct", "osqp_direct_", ("osqp", "scipy"), frozenset({QP}), "polygon",
                    "pip install osqp"),
    )
}

#: Backend modules given as objects to :func:`register_backend` (by backend name).
_MODULES: dict = {}


def register_backend(info: BackendInfo, module=None, *, replace: bool = False) -> BackendInfo:
    """Add a backend (the one place a backend is declared).

    ``module``: the backend module object (with ``build`` and optionally ``solve_many``);
    if None, ``info.module`` is imported when the backend is first used. Raises
    BackendError if the name is taken (unless ``replace``) or ``kinds`` names neither a
    kind nor a registered criterion.
    """
    if info.name in REGISTRY and not replace:
        raise BackendError(f"backend {info.name!r} is already registered; pass replace=True")
    unknown = [k for k in info.kinds if k not in _ALL_KINDS and k not in criteria]
    if unknown:
        raise BackendError(f"backend {info.name!r}: kinds {unknown} are neither criterion kinds "
                           f"{sorted(_ALL_KINDS)} nor registered criteria")
    REGISTRY[info.name] = info
    if module is not None:
        _MODULES[info.name] = module
    else:
        _MODULES.pop(info.name, None)
    return info


@dataclass
class RawBatch:
    """What a backend's ``solve_many`` returns for N frames (before the front door checks).

    Frames whose ``status`` is not ``"optimal"`` are handed back: the front door solves them
    per frame and notes ``raw_status`` (why) on their Solution.
    """

    status: np.ndarray             # (N,) object: "optimal" | "infeasible" | "failed"
    x: np.ndarray                  # (N, n) full variables (NaN rows where not optimal)
    iterations: np.ndarray         # (N,) int
    solve_time: np.ndarray         # (N,) s: the frame's own update + solve
    raw_status: np.ndarray         # (N,) object: the solver's word, or why handed back
    setup_time: float = 0.0        # s: the batched set-up of all frames
    extras: list | None = None     # per-frame dicts (warm-start data for the next frame)


@dataclass
class RawResult:
    """What a compiled backend returns for one solve (before the front door checks it)."""

    status: str                    # "optimal" | "infeasible" | "failed"
    x: np.ndarray | None
    iterations: int = -1
    solve_time: float = float("nan")
    raw_status: str = ""
    extras: dict = field(default_factory=dict)


def installed() -> list[str]:
    """Names of the installed backends."""
    return [n for n, b in REGISTRY.items() if b.installed]


def backends() -> list[dict]:
    """One dict per backend: name, installed, criteria, cone, extra (how to install)."""
    return [dict(name=b.name, installed=b.installed, criteria=sorted(b.criteria), cone=b.cone,
                 extra=b.extra) for b in REGISTRY.values()]


def choose_backend(criterion="activation2", *, exact_cones: bool = False) -> str:
    """The backend ``backend="auto"`` means, for ``criterion`` (a name or a Criterion).

    The rule (one for :func:`musclefit.optim.solve`, :func:`musclefit.optim.solve_many`
    and the motion pipeline): the installed backend of lowest ``auto_rank`` that takes the
    criterion's kind, i.e. **daqp** for the quadratic (QP), min-max (LP+QP) and cubed
    (SOCP/power-cone kind, by SQP on DAQP) criteria (measured fastest; the cones as
    inscribed 32-facet polygons, HiGHS for min-max's LP stage), **clarabel** (exact cones)
    when DAQP is missing, **ipopt** when neither is installed. ``exact_cones=True`` (what
    the per-frame front door passes for a Problem with cones) skips the polygon backends, so
    an exact cone stays exact: clarabel, then ipopt.

    Raises
    ------
    BackendError
        No installed backend takes the criterion (naming the installed ones).
    """
    crit = get_criterion(criterion)
    ranked = sorted((b for b in REGISTRY.values() if b.auto_rank is not None),
                    key=lambda b: b.auto_rank)
    for b in ranked:
        if b.takes(crit) and not (exact_cones and b.cone == "polygon") and b.installed:
            return b.name
    inst = installed()
    raise BackendError(f"no installed backend takes criterion {crit.name!r}"
                       f"{' with exact cones' if exact_cones else ''}; installed: {', '.join(inst)}; "
                       "pip install daqp cvxpy clarabel")


def choose_fallback(primary: str, criterion) -> str | None:
    """The ``fallback="auto"`` backend: the installed one of lowest ``fallback_rank`` other
    than ``primary`` that takes the criterion (clarabel, ipopt, osqp), or None."""
    crit = get_criterion(criterion)
    ranked = sorted((b for b in REGISTRY.values() if b.fallback_rank is not None),
                    key=lambda b: b.fallback_rank)
    for b in ranked:
        if b.name != primary and b.takes(crit) and b.installed:
            return b.name
    return None


def check_backend(name: str, criterion: str | None = None) -> BackendInfo:
    """The :class:`BackendInfo` of ``name`` after :func:`get_backend`'s checks, without
    importing the backend (the fallback's cvxpy import alone takes 1.4 s of start-up, paid
    only if the fallback is used).

    Raises
    ------
    BackendError
        As :func:`get_backend`.
    """
    info = REGISTRY.get(name)
    if info is None:
        raise BackendError(f"unknown backend {name!r}; installed backends: {installed()} "
                           f"(all known: {sorted(REGISTRY)})")
    if not info.installed:
        missing = [r for r in info.requires if importlib.util.find_spec(r) is None]
        raise BackendError(f"backend {name!r} is not installed (missing {missing}); "
                           f"{info.extra}. Installed backends: {installed()}")
    if criterion is not None and not info.takes(criterion):
        criterion = getattr(criterion, "name", criterion)
        able = [n for n in installed() if REGISTRY[n].takes(criterion)]
        raise BackendError(f"backend {name!r} cannot take criterion {criterion!r} "
                           f"(it takes {sorted(info.criteria)}); backends that can: {able}")
    return info


def get_backend(name: str, criterion: str | None = None):
    """Return ``(info, module)`` of backend ``name``, importing it now.

    Raises
    ------
    BackendError
        Unknown or uninstalled backend (lists the installed ones and what to install),
        or a criterion the backend cannot take (naming both).
    """
    info = check_backend(name, criterion)
    mod = _MODULES.get(name)
    if mod is None:
        mod = importlib.import_module(info.module if "." in info.module else f"{__name__}.{info.module}")
    return info, mod


def polygon_rows(std, n_facets: int):
    """``G y <= h`` of the problem's inequalities plus every cone as an inscribed polygon."""
    from musclefit.optim.problem import cone_to_polygon
    Gs, hs = [], []
    if std.G is not None:
        Gs.append(std.G)
        hs.append(std.h)
    for C in std.cones:
        G, h = cone_to_polygon(C, n_facets, inscribed=True)
        Gs.append(G)
        hs.append(h)
    if not Gs:
        return None, None
    return np.vstack(Gs), np.concatenate(hs)


def warm_y(warm, N: int):
    """The previous frame's full variable vector (with reserves) if its size fits, else None."""
    if warm is None:
        return None
    y = warm.extras.get("y") if warm.extras else None
    if y is None:
        y = warm.x
    return y if y is not None and y.shape == (N,) else None
