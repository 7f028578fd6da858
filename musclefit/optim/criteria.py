"""Criteria of static optimisation, chosen by name, and the standard form backends take.

Every criterion is a sum over the muscle variables of a power of an affine function,

.. math:: J(x) = \\sum_i (c_i x_i - d_i)^p,

so one description (``c, d, p``) serves all backends:

============  =====================================  ===========================  ========
name          J(x)                                   c_i, d_i                     kind
============  =====================================  ===========================  ========
activation2   sum w a^2,  a = (x - passive)/scale    sqrt(w)/scale, c*passive     QP
stress2       sum w (x / pcsa)^2                     sqrt(w)/pcsa, 0              QP
force2        sum w x^2 (seed 001 "force function")  sqrt(w), 0                   QP
activation3   sum w a^3, a >= 0                      w^(1/3)/scale, c*passive     SOCP/power-cone (NLP for IPOPT, SQP for DAQP)
minmax        max w a, then sum w a^2 s.t. max <= t*  see below                    LP+QP
============  =====================================  ===========================  ========

The table is the registry :data:`criteria`: each row is a :class:`Criterion` carrying its
coefficient function ``(scale, passive, pcsa, weights) -> (c, d)`` (vectorised over
frames), its power, its kind and, for ``minmax``, the stage-1 coefficients ``e = w/scale,
f = e*passive``. Backends take *kinds* and branch on the standard form's ``power`` and
``two_stage``, so :func:`register_criterion` of a new criterion of a known kind is the whole
change: the per-frame backends, the batched path (QP kind) and the CLI choices follow.

``activation3`` is convex only for ``a >= 0``; it enforces ``x_i >= passive_i`` (which
``lb = passive`` already does for a muscle).

``minmax`` is solved in two stages so that its answer does not depend on the solver
(the min-max optimum is usually not unique: only the muscles at the maximum are fixed):

1. ``t* = min t  s.t.  w_i a_i <= t`` and all constraints  (LP);
2. ``min sum w_i a_i^2  s.t.  w_i a_i <= t* (1 + MINMAX_REL_SLACK) + MINMAX_ABS_SLACK``
   (QP), slack 1e-3 relative and 1e-9 absolute.

Why 1e-3 and not smaller: the min-max solution set is thin, so the stage-2 optimum is
very sensitive to the bound. Measured on a shoulder-size problem (t* = 0.1079): the
stage-2 objective is 0.6217, 0.6205, 0.6132, 0.6083, 0.5876 for relative slacks 1e-7,
1e-6, 1e-5, 1e-4, 1e-3, i.e. d J / d t_b ~ 1e4 at 1e-6 but ~2e2 at 1e-3. Solvers agree
on t* to ~5e-9 relative, which at 1e-6 slack left 1e-5..2e-4 relative differences in J
between Clarabel, IPOPT and DAQP; at 1e-3 the answer is solver-independent to < 1e-6.
A 0.1 % margin on the largest activation is physically nothing.

Reserves (when requested) add ``reserve_weight * ||z||^2`` to every stage.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from musclefit.errors import ProblemError

__all__ = ["Criterion", "criteria", "get_criterion", "register_criterion", "MINMAX_REL_SLACK",
           "MINMAX_ABS_SLACK", "StandardForm", "standard_form", "KINDS", "QP", "LP_QP", "CONE"]

MINMAX_REL_SLACK = 1e-3
MINMAX_ABS_SLACK = 1e-9

#: Criterion kinds. A backend declares the kinds it takes (``BackendInfo.kinds``).
QP = "QP"                     # sum (c x - d)^2: one convex quadratic programme
LP_QP = "LP+QP"               # two stages: LP  min max (e x - f), then the QP under that bound
CONE = "SOCP/power-cone"      # sum (c x - d)^3 with c x - d >= 0: a cone programme, smooth NLP
KINDS = {QP: "quadratic programme (diagonal Hessian)",
         LP_QP: "LP (min-max stage) then QP (sum of squares under the max bound)",
         CONE: "cubed sum: second-order/power-cone programme, smooth NLP for IPOPT, SQP for DAQP"}


def _activation_cd(root):
    def cd(scale, passive, pcsa, w):
        c = root(w) / scale
        return c, c * passive
    return cd


def _stress_cd(scale, passive, pcsa, w):
    c = np.sqrt(w) / pcsa
    return c, np.zeros_like(c)


def _force_cd(scale, passive, pcsa, w):
    c = np.sqrt(w)
    return c, np.zeros_like(c)


def _minmax_ef(scale, passive, pcsa, w):
    e = w / scale
    return e, e * passive


@dataclass(frozen=True)
class Criterion:
    """A criterion as data: ``J = sum_i (c_i x_i - d_i)^power`` over the muscle variables.

    Parameters
    ----------
    name, kind, power, description
        ``kind`` is one of :data:`KINDS` (``"QP"``, ``"LP+QP"``, ``"SOCP/power-cone"``);
        ``power`` 2 (QP, LP+QP: the power of the second stage) or 3 (SOCP/power-cone).
    coefficients : callable ``(scale, passive, pcsa, weights) -> (c, d)``
        Vectorised over frames: ``scale`` and ``passive`` are (..., k) arrays,
        ``weights`` (k,) or (..., k) (already resolved, 1 by default), ``pcsa`` (k,) or
        None; elementwise numpy, so that ``c`` and ``d`` broadcast to the shape of
        ``scale``. Call it through
        :meth:`coefficients_of`, which checks ``needs_pcsa`` and broadcasts.
    stage1 : callable ``(scale, passive, pcsa, weights) -> (e, f)``, optional
        Two-stage (``LP+QP``) criteria only: stage 1 minimises ``t`` subject to
        ``e_i x_i - f_i <= t``; stage 2 minimises ``J`` subject to
        ``e_i x_i - f_i <= t* (1 + MINMAX_REL_SLACK) + MINMAX_ABS_SLACK``.
    needs_pcsa : bool
        The coefficients use ``pcsa`` (``Problem.pcsa`` must be given).
    floor_at_passive : bool
        Enforce ``x_i >= passive_i`` on the muscles (the cube is convex only for
        ``c x - d >= 0``).

    ``stages`` (1 or 2) and :meth:`objective` derive from these. A new criterion is one
    :func:`register_criterion` call: the backends that take its ``kind`` (see
    :func:`musclefit.optim.backends`), the batched path, the CLI's choices and
    :func:`musclefit.optim.choose_backend` follow from the registry.
    """

    name: str
    kind: str
    power: int
    description: str
    coefficients: Callable | None = None
    stage1: Callable | None = None
    needs_pcsa: bool = False
    floor_at_passive: bool = False

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ProblemError(f"criterion {self.name!r}: kind {self.kind!r} is not one of {sorted(KINDS)}")
        want = 3 if self.kind == CONE else 2
        if self.power != want:
            raise ProblemError(f"criterion {self.name!r}: kind {self.kind!r} has power {want}, not {self.power}")
        if (self.kind == LP_QP) != (self.stage1 is not None):
            raise ProblemError(f"criterion {self.name!r}: stage1 coefficients are given with, and only with, "
                               f"kind {LP_QP!r}")

    @property
    def is_qp(self) -> bool:
        return self.kind == QP

    @property
    def stages(self) -> int:
        """1, or 2 for the min-max kind (LP, then QP)."""
        return 2 if self.stage1 is not None else 1

    def _need(self, pcsa):
        if self.coefficients is None:
            raise ProblemError(f"criterion {self.name!r} has no coefficients function")
        if self.needs_pcsa and pcsa is None:
            raise ProblemError(f"criterion {self.name!r} needs Problem.pcsa (m^2, one per muscle)")

    def coefficients_of(self, scale, passive, pcsa=None, weights=None):
        """``(c, d)`` with the shape of ``scale`` (any leading frame axes)."""
        self._need(pcsa)
        sh = np.shape(scale)
        w = np.ones(sh) if weights is None else weights
        c, d = self.coefficients(scale, passive, pcsa, w)
        return _shaped(c, sh), _shaped(d, sh)

    def stage1_of(self, scale, passive, pcsa=None, weights=None):
        """``(e, f)`` of the min-max stage, shaped like ``scale``; None for one-stage kinds."""
        if self.stage1 is None:
            return None, None
        sh = np.shape(scale)
        w = np.ones(sh) if weights is None else weights
        e, f = self.stage1(scale, passive, pcsa, w)
        return _shaped(e, sh), _shaped(f, sh)

    def objective(self, xm, scale, passive, pcsa=None, weights=None):
        """``J`` at the muscle forces ``xm`` (..., k), summed over the last axis (min-max:
        its stage-2 value). Reserve penalties are not included."""
        c, d = self.coefficients_of(scale, passive, pcsa, weights)
        v = c * np.asarray(xm, dtype=float) - d
        if self.power == 3:
            return np.sum(np.maximum(v, 0.0) ** 3, axis=-1)
        return np.sum(v * v, axis=-1)


def _shaped(v, sh):
    v = np.asarray(v, dtype=float)
    return v if v.shape == sh else np.broadcast_to(v, sh)


criteria: dict[str, Criterion] = {}


def register_criterion(criterion: Criterion, *, replace: bool = False) -> Criterion:
    """Add ``criterion`` to :data:`criteria` (the one place a criterion is declared).

    Raises ProblemError if the name is taken (unless ``replace``) or it has no
    ``coefficients``. Returns the criterion.
    """
    if not isinstance(criterion, Criterion):
        raise ProblemError(f"register_criterion takes a Criterion, not {type(criterion).__name__}")
    if criterion.coefficients is None:
        raise ProblemError(f"criterion {criterion.name!r} has no coefficients function")
    if criterion.name in criteria and not replace:
        raise ProblemError(f"criterion {criterion.name!r} is already registered; pass replace=True")
    criteria[criterion.name] = criterion
    return criterion


for _c in (
        Criterion("activation2", QP, 2, "sum of squared activations (default)", _activation_cd(np.sqrt)),
        Criterion("stress2", QP, 2, "sum of squared muscle stresses x/pcsa", _stress_cd, needs_pcsa=True),
        Criterion("force2", QP, 2, "sum of squared muscle forces (seed 001 force function)", _force_cd),
        Criterion("activation3", CONE, 3, "sum of cubed activations, activations >= 0 (NLP for IPOPT)",
                  _activation_cd(np.cbrt), floor_at_passive=True),
        Criterion("minmax", LP_QP, 2,
                  "minimise the largest activation, then the sum of squared activations "
                  "subject to max activation <= t*(1 + 1e-3)", _activation_cd(np.sqrt), stage1=_minmax_ef),
):
    register_criterion(_c)
del _c


def get_criterion(name) -> Criterion:
    """The registered criterion ``name`` (a :class:`Criterion` is returned as it is)."""
    if isinstance(name, Criterion):
        return name
    try:
        return criteria[name]
    except (KeyError, TypeError):
        raise ProblemError(f"unknown criterion {name!r}; choose one of {sorted(criteria)}") from None


@dataclass(frozen=True, eq=False)
class StandardForm:
    """Per-frame numbers in the form every backend takes (reserves already appended).

    Variables ``y = [x, z]`` (``z``: reserves, possibly empty), ``N = n + r``::

        A y = b, lb <= y <= ub, G y <= h, ||(C_j y)[1:]|| <= (C_j y)[0]
        J = obj_factor * [ sum_i (c_i y[obj_idx_i] - d_i)^power + q sum z^2 ]
        minmax: e_i y[obj_idx_i] - f_i <= t    (e = w/scale, f = e*passive),
                stage 1 minimises t + q1 sum z^2

    ``c, d, q`` are normalised by ``kappa = mean(c) * mean(scale)`` (``obj_factor =
    kappa^power``) so that every criterion reaches the solvers with the curvature of
    ``activation2`` (~1/scale^2): the argmin is unchanged, and ADMM/interior-point
    tolerances mean the same thing for ``stress2`` (raw objective ~1e10 Pa^2) as for
    ``activation2`` (~1). Measured: OSQP at eps 1e-9 failed on raw ``stress2``.
    """

    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    G: np.ndarray | None
    h: np.ndarray | None
    cones: tuple
    obj_idx: np.ndarray
    c: np.ndarray
    d: np.ndarray
    z_idx: np.ndarray
    q: float
    q1: float
    obj_factor: float
    e: np.ndarray | None
    f: np.ndarray | None
    power: int
    criterion: str
    n: int
    kind: str = QP

    @property
    def two_stage(self) -> bool:
        """The min-max kind: stage 1 (``e, f``) then stage 2."""
        return self.e is not None

    @property
    def N(self) -> int:
        return self.lb.shape[0]


def standard_form(p, crit: Criterion, use_reserves: bool = False) -> StandardForm:
    """Map a :class:`~musclefit.optim.Problem` and a criterion to a :class:`StandardForm`."""
    idx = p.muscle_idx
    w = p.weight_vector()
    name = crit.name
    c, d = crit.coefficients_of(p.scale, p.passive, p.pcsa, w)
    e, f = crit.stage1_of(p.scale, p.passive, p.pcsa, w)
    lb = p.lb
    if crit.floor_at_passive:
        # a >= 0 keeps the cube convex; lb = passive already says so for a muscle.
        lb = lb.copy()
        lb[idx] = np.maximum(lb[idx], p.passive)
        if np.any(lb > p.ub):
            j = int(np.flatnonzero(lb > p.ub)[0])
            raise ProblemError(f"criterion {name!r} needs x >= passive, but variable {j} "
                               f"({p.var_name(j)!r}) has ub < passive")
    kappa = float(np.mean(c) * np.mean(p.scale))
    if not kappa > 0:
        kappa = 1.0
    c, d = c / kappa, d / kappa
    fac = kappa ** crit.power
    A, ub, G, cones = p.A_eq, p.ub, p.G, p.cones
    n = p.n
    z_idx = _EMPTY
    if use_reserves:
        R = p.reserves if p.reserves is not None else np.eye(p.m)
        r = R.shape[1]
        A = np.hstack([A, R])
        lb = np.concatenate([lb, np.full(r, -np.inf)])
        ub = np.concatenate([ub, np.full(r, np.inf)])
        if G is not None:
            G = np.hstack([G, np.zeros((G.shape[0], r))])
        cones = tuple(np.hstack([C, np.zeros((3, r))]) for C in cones)
        z_idx = np.arange(n, n + r)
    q = float(p.reserve_weight)
    return StandardForm(A, p.b_eq, lb, ub, G, p.h, cones, idx, c, d, z_idx,
                        q / fac, q, fac, e, f, crit.power, name, n, crit.kind)


_EMPTY = np.zeros(0, dtype=np.intp)


def objective_value(std: StandardForm, y: np.ndarray) -> float:
    """Criterion value at ``y`` (for minmax: the stage-2 value, sum w a^2), in the
    criterion's own units (the normalisation undone), reserve penalty included."""
    v = std.c * y[std.obj_idx] - std.d
    J = float(np.sum(v ** 2)) if std.power == 2 else float(np.sum(np.maximum(v, 0.0) ** 3))
    if std.z_idx.size:
        J += std.q * float(y[std.z_idx] @ y[std.z_idx])
    return std.obj_factor * J
