"""One frame's static-optimisation problem, as numbers.

The shoulder model builds these numbers; everything here is model-independent.

Notation (SI units throughout: N for forces, N m for moments, m^2 for PCSA)::

    variables      x in R^n, named (muscle tensions, joint reaction components, ...)
    equilibrium    A_eq x = b_eq                      (18 x n for the shoulder)
    bounds         lb <= x <= ub                      (lb = -inf / ub = +inf allowed)
    inequalities   G x <= h                           (optional)
    cones          ||(C_j x)[1:]||_2 <= (C_j x)[0]    (optional, C_j is 3 x n)
    muscles        x_i, i in muscle_idx, with activation a_i = (x_i - passive_i) / scale_i

For a muscle, ``passive_i = F0 fp(l)`` and ``scale_i = F0 fl(l) fv(v)``; with
``lb = passive`` and ``ub = passive + scale`` the activation lies in [0, 1].

Reserve actuators (used only when a frame is infeasible and the caller asks for them):
``reserves`` is an ``m x r`` matrix R of reserve directions (default: the identity, one
reserve per equation) and the equilibrium becomes ``A_eq x + R z = b_eq`` with the penalty
``reserve_weight * ||z||^2`` added to the criterion. ``reserve_weight`` is in units of
criterion per (N or N m)^2; the default 1.0 makes a 1 N reserve cost as much as one muscle
at full activation, so reserves carry only what the muscles cannot.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from musclefit.errors import ProblemError


def _issparse(a) -> bool:
    """A scipy.sparse matrix (checked without importing scipy.sparse, which costs start-up)."""
    return type(a).__module__.startswith("scipy.sparse")

__all__ = ["Problem", "ProblemBatch", "cone_to_polygon", "gh_cone_matrix"]

#: Default reserve penalty (criterion units per (N or N m)^2). See the module docstring.
DEFAULT_RESERVE_WEIGHT = 1.0


def _as_vec(v, dtype=float):
    return None if v is None else np.asarray(v, dtype=dtype).reshape(-1)


@dataclass(frozen=True, eq=False)
class Problem:
    """Numbers of one frame's static-optimisation problem (see the module docstring).

    Arrays are stored as given (converted to float arrays, not copied when they already
    are): treat them as immutable. ``check()`` validates everything and names the
    offending field, row or element; :func:`musclefit.optim.solve` calls it unless told
    not to.

    Parameters
    ----------
    A_eq : (m, n) array or scipy.sparse matrix
        Equilibrium matrix.
    b_eq : (m,) array
        Right-hand side (external and inertial loads moved across).
    lb, ub : (n,) arrays
        Bounds; ``-inf`` / ``+inf`` for free reaction components.
    muscle_idx : (k,) int array
        Indices of the muscle variables in ``x``.
    scale : (k,) array
        Activation denominators ``F0 fl fv`` [N], > 0.
    passive : (k,) array
        Passive forces ``F0 fp`` [N].
    pcsa : (k,) array, optional
        Physiological cross-sectional areas [m^2] (needed by ``stress2``).
    weights : (k,) array or mapping name -> weight, optional
        Per-muscle criterion weights (default 1). A mapping names muscle variables;
        muscles it does not name get weight 1. A zero weight leaves the criterion not
        strictly convex in that muscle and costs accuracy (measured on two muscles:
        DAQP 3e-3 N, Clarabel 2e-4 N off the unique answer); prefer a small positive one.
    names : sequence of n str, optional
        Variable names (default ``x0, x1, ...``).
    eq_names : sequence of m str, optional
        Equation names, used in messages (default ``eq0, ...``).
    G, h : (p, n) and (p,) arrays, optional
        Linear inequalities ``G x <= h``.
    cones : sequence of (3, n) arrays
        Second-order cones ``||(C x)[1:]|| <= (C x)[0]``.
    reserves : (m, r) array, optional
        Reserve directions; default identity when reserves are requested.
    reserve_weight : float
        Reserve penalty weight, default :data:`DEFAULT_RESERVE_WEIGHT`.
    """

    A_eq: np.ndarray
    b_eq: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    muscle_idx: np.ndarray
    scale: np.ndarray
    passive: np.ndarray
    pcsa: np.ndarray | None = None
    weights: np.ndarray | Mapping[str, float] | None = None
    names: tuple[str, ...] | None = None
    eq_names: tuple[str, ...] | None = None
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    cones: tuple[np.ndarray, ...] = field(default_factory=tuple)
    reserves: np.ndarray | None = None
    reserve_weight: float = DEFAULT_RESERVE_WEIGHT

    def __post_init__(self):
        s = object.__setattr__
        A = self.A_eq
        if _issparse(A):
            A = A.toarray()
        s(self, "A_eq", np.asarray(A, dtype=float))
        for f in ("b_eq", "lb", "ub", "scale", "passive", "pcsa", "h"):
            s(self, f, _as_vec(getattr(self, f)))
        s(self, "muscle_idx", np.asarray(self.muscle_idx, dtype=np.intp).reshape(-1))
        if self.weights is not None and not isinstance(self.weights, Mapping):
            s(self, "weights", _as_vec(self.weights))
        if self.G is not None:
            G = self.G.toarray() if _issparse(self.G) else self.G
            s(self, "G", np.asarray(G, dtype=float))
        s(self, "cones", tuple(np.asarray(C.toarray() if _issparse(C) else C, dtype=float)
                               for C in self.cones))
        if self.reserves is not None:
            s(self, "reserves", np.asarray(self.reserves, dtype=float))
        if self.names is not None:
            s(self, "names", tuple(self.names))
        if self.eq_names is not None:
            s(self, "eq_names", tuple(self.eq_names))

    # ------------------------------------------------------------------ sizes, names
    @property
    def n(self) -> int:
        """Number of variables."""
        return self.lb.shape[0]

    @property
    def m(self) -> int:
        """Number of equilibrium equations."""
        return self.b_eq.shape[0]

    def var_name(self, i: int) -> str:
        return self.names[i] if self.names is not None else f"x{i}"

    def eq_name(self, j: int) -> str:
        return self.eq_names[j] if self.eq_names is not None else f"eq{j}"

    def weight_vector(self) -> np.ndarray:
        """Per-muscle weights as a (k,) array (resolving a name mapping)."""
        k = self.muscle_idx.shape[0]
        w = self.weights
        if w is None:
            return np.ones(k)
        if isinstance(w, Mapping):
            pos = {self.var_name(int(i)): j for j, i in enumerate(self.muscle_idx)}
            out = np.ones(k)
            for name, val in w.items():
                if name not in pos:
                    close = sorted(pos)[:5]
                    raise ProblemError(
                        f"Problem.weights names {name!r}, which is not a muscle variable; "
                        f"use one of the muscle names (e.g. {close}) or pass a (k,) array")
                out[pos[name]] = float(val)
            return out
        return w

    # ------------------------------------------------------------------ validation
    def check(self) -> "Problem":
        """Validate shapes and values; return self.

        Raises
        ------
        ProblemError
            Naming the field, and the row / element / variable at fault, and what to do.
        """
        n = self.lb.shape[0] if self.lb.ndim == 1 else -1
        m = self.b_eq.shape[0]
        A = self.A_eq
        if A.ndim != 2 or A.shape != (m, n):
            raise ProblemError(f"Problem.A_eq has shape {A.shape}; expected (m, n) = ({m}, {n}) "
                               "from len(b_eq) and len(lb)")
        for f in ("ub",):
            if getattr(self, f).shape != (n,):
                raise ProblemError(f"Problem.{f} has shape {getattr(self, f).shape}; expected ({n},)")
        if self.names is not None:
            if len(self.names) != n:
                raise ProblemError(f"Problem.names has {len(self.names)} entries; expected {n}")
            if len(set(self.names)) != n:
                dup = [x for x in self.names if self.names.count(x) > 1][0]
                raise ProblemError(f"Problem.names repeats {dup!r}; variable names must be unique")
        if self.eq_names is not None and len(self.eq_names) != m:
            raise ProblemError(f"Problem.eq_names has {len(self.eq_names)} entries; expected {m}")
        _finite("A_eq", A, self)
        _finite("b_eq", self.b_eq, self)
        for f in ("lb", "ub"):
            bad = np.flatnonzero(np.isnan(getattr(self, f)))
            if bad.size:
                raise ProblemError(f"Problem.{f}[{bad[0]}] (variable {self.var_name(bad[0])!r}) "
                                   "is NaN; use -inf/+inf for an absent bound")
        bad = np.flatnonzero(self.lb > self.ub)
        if bad.size:
            i = bad[0]
            raise ProblemError(f"Problem bounds of variable {i} ({self.var_name(i)!r}): "
                               f"lb = {self.lb[i]:g} > ub = {self.ub[i]:g}; fix the muscle "
                               "passive/maximal force or the reaction bounds")
        bad = np.flatnonzero((self.lb == np.inf) | (self.ub == -np.inf))
        if bad.size:
            raise ProblemError(f"Problem bounds of variable {bad[0]} ({self.var_name(bad[0])!r}) "
                               "exclude every finite value (lb = +inf or ub = -inf)")
        idx = self.muscle_idx
        k = idx.shape[0]
        if k == 0:
            raise ProblemError("Problem.muscle_idx is empty; the criteria need muscle variables")
        if idx.min() < 0 or idx.max() >= n:
            raise ProblemError(f"Problem.muscle_idx has indices outside [0, {n}); "
                               f"got min {idx.min()}, max {idx.max()}")
        if np.unique(idx).size != k:
            raise ProblemError("Problem.muscle_idx repeats an index; each muscle once")
        for f in ("scale", "passive", "pcsa"):
            v = getattr(self, f)
            if v is None:
                continue
            if v.shape != (k,):
                raise ProblemError(f"Problem.{f} has shape {v.shape}; expected ({k},), one per "
                                   "entry of muscle_idx")
            _finite(f, v, self, muscle=True)
        for f in ("scale", "pcsa"):
            v = getattr(self, f)
            if v is not None and np.any(v <= 0):
                j = int(np.flatnonzero(v <= 0)[0])
                raise ProblemError(f"Problem.{f}[{j}] (muscle {self.var_name(idx[j])!r}) = {v[j]:g}; "
                                   "must be > 0 (a muscle that cannot produce active force: "
                                   "drop it or give it a tiny positive value)")
        w = self.weight_vector()
        if w.shape != (k,):
            raise ProblemError(f"Problem.weights has shape {w.shape}; expected ({k},)")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            j = int(np.flatnonzero(~np.isfinite(w) | (w < 0))[0])
            raise ProblemError(f"Problem.weights[{j}] (muscle {self.var_name(idx[j])!r}) = {w[j]}; "
                               "weights must be finite and >= 0")
        if (self.G is None) != (self.h is None):
            raise ProblemError("Problem.G and Problem.h must be given together")
        if self.G is not None:
            p = self.h.shape[0]
            if self.G.shape != (p, n):
                raise ProblemError(f"Problem.G has shape {self.G.shape}; expected ({p}, {n})")
            _finite("G", self.G, self)
            _finite("h", self.h, self)
        for j, C in enumerate(self.cones):
            if C.shape != (3, n):
                raise ProblemError(f"Problem.cones[{j}] has shape {C.shape}; expected (3, {n}): "
                                   "rows [normal; tangent1; tangent2] as linear maps of x")
            _finite(f"cones[{j}]", C, self)
        if self.reserves is not None:
            if self.reserves.ndim != 2 or self.reserves.shape[0] != m:
                raise ProblemError(f"Problem.reserves has shape {self.reserves.shape}; expected "
                                   f"({m}, r): one column per reserve direction")
            _finite("reserves", self.reserves, self)
        if not (math.isfinite(self.reserve_weight) and self.reserve_weight > 0):
            raise ProblemError(f"Problem.reserve_weight = {self.reserve_weight}; must be finite, > 0")
        return self

    # ------------------------------------------------------------------ structure
    def structure_key(self) -> tuple:
        """Hashable key of everything a compiled solver depends on except the numbers.

        Two frames with equal keys can share one compiled solver: same sizes, same muscle
        indices, same pattern of finite bounds, same number of inequalities and cones,
        same reserve shape, same weighting kind.
        """
        return (
            self.lb.shape[0], self.b_eq.shape[0], self.muscle_idx.tobytes(),
            np.isfinite(self.lb).tobytes(), np.isfinite(self.ub).tobytes(),
            None if self.G is None else self.G.shape[0], len(self.cones),
            None if self.reserves is None else self.reserves.shape[1],
            self.pcsa is not None,
        )


#: Problems a :class:`ProblemBatch` keeps once made (twice the pipeline's chunk of frames).
KEPT_PROBLEMS = 512


@dataclass(frozen=True, eq=False, kw_only=True)
class ProblemBatch:
    """N frames of one structure, as stacked arrays (keyword construction).

    Frame ``j`` is :meth:`problem` ``(j)``, the :class:`Problem` with ``A_eq = A[j]``,
    ``b_eq = b[j]``, ``lb = lb[j]``, ``ub = ub[j]``, ``scale = scale[j]``, ``passive =
    passive[j]``, the shared ``muscle_idx``, ``pcsa``, ``weights``, ``names``,
    ``eq_names``, ``reserves``, ``reserve_weight``, and, when ``cone`` is given, the one
    cone ``C`` (3 x n) that is zero except ``C[:, cone_idx] = cone[j]``. Every frame must
    have the same pattern of finite bounds (:meth:`check` says which frame does not).

    Parameters
    ----------
    A : (N, m, n), b : (N, m), lb, ub : (N, n)
    muscle_idx : (k,) int
    scale, passive : (N, k)
    pcsa : (k,), optional
    weights : (k,) array or mapping name -> weight, optional (as :class:`Problem`)
    cone : (N, 3, q), optional, with cone_idx : (q,) int
        E.g. the GH stability cone rows on the GH reaction (q = 3).
    names, eq_names, reserves, reserve_weight : as :class:`Problem`
    """

    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    muscle_idx: np.ndarray
    scale: np.ndarray
    passive: np.ndarray
    pcsa: np.ndarray | None = None
    weights: np.ndarray | Mapping[str, float] | None = None
    cone: np.ndarray | None = None
    cone_idx: np.ndarray | None = None
    names: tuple[str, ...] | None = None
    eq_names: tuple[str, ...] | None = None
    reserves: np.ndarray | None = None
    reserve_weight: float = DEFAULT_RESERVE_WEIGHT

    def __post_init__(self):
        s = object.__setattr__
        for f in ("A", "b", "lb", "ub", "scale", "passive", "pcsa", "cone", "reserves"):
            v = getattr(self, f)
            if v is not None:
                s(self, f, np.asarray(v, dtype=float))
        s(self, "muscle_idx", np.asarray(self.muscle_idx, dtype=np.intp).reshape(-1))
        if self.cone_idx is not None:
            s(self, "cone_idx", np.asarray(self.cone_idx, dtype=np.intp).reshape(-1))
        if self.weights is not None and not isinstance(self.weights, Mapping):
            s(self, "weights", _as_vec(self.weights))
        if self.names is not None:
            s(self, "names", tuple(self.names))
        if self.eq_names is not None:
            s(self, "eq_names", tuple(self.eq_names))

    @classmethod
    def from_assembled(cls, asm, pcsa=None, gh_cone: bool = True, weights=None) -> "ProblemBatch":
        """The frames of a :class:`musclefit.statics.Assembled` batch: frame ``j`` equals
        ``musclefit.statics.problem_of(asm, j, pcsa, gh_cone=gh_cone, weights=weights)``."""
        lay = asm.layout
        return cls(A=asm.A, b=asm.b, lb=asm.lb, ub=asm.ub, muscle_idx=np.arange(lay.n_muscles),
                   scale=asm.scale, passive=asm.passive, pcsa=pcsa, weights=weights,
                   cone=asm.cone if gh_cone else None,
                   cone_idx=np.arange(lay.gh.start, lay.gh.stop) if gh_cone else None,
                   names=lay.names, eq_names=lay.eq_names)

    # ------------------------------------------------------------------ sizes, frames
    def __len__(self) -> int:
        return self.A.shape[0]

    @property
    def n_frames(self) -> int:
        return self.A.shape[0]

    @property
    def n(self) -> int:
        return self.A.shape[2]

    @property
    def m(self) -> int:
        return self.A.shape[1]

    def __getitem__(self, sl: slice) -> "ProblemBatch":
        """The frames ``sl`` (a slice) as a batch (views, no copies)."""
        if not isinstance(sl, slice):
            raise TypeError("ProblemBatch[...] takes a slice; use problem(j) for one frame")
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        for f in ("A", "b", "lb", "ub", "scale", "passive", "cone"):
            if kw[f] is not None:
                kw[f] = kw[f][sl]
        return ProblemBatch(**kw)

    def problem(self, j: int) -> Problem:
        """Frame ``j`` as a :class:`Problem` (the last :data:`KEPT_PROBLEMS` made are kept: an
        infeasible frame's is asked for by its solve and again by its diagnosis, after its
        chunk of the motion; a batch of any length keeps no more)."""
        made = self.__dict__.get("_made")
        if made is None:
            made = {}
            object.__setattr__(self, "_made", made)
        p = made.get(j)
        if p is None:
            if len(made) >= KEPT_PROBLEMS:
                del made[next(iter(made))]           # the oldest (dicts keep their order)
            p = made[j] = self._problem(j)
        return p

    def _problem(self, j: int) -> Problem:
        cones = ()
        if self.cone is not None:
            C = np.zeros((3, self.n))
            C[:, self.cone_idx] = self.cone[j]
            cones = (C,)
        return Problem(A_eq=self.A[j], b_eq=self.b[j], lb=self.lb[j], ub=self.ub[j],
                       muscle_idx=self.muscle_idx, scale=self.scale[j], passive=self.passive[j],
                       pcsa=self.pcsa, weights=self.weights, names=self.names, eq_names=self.eq_names,
                       cones=cones, reserves=self.reserves, reserve_weight=self.reserve_weight)

    def weight_vector(self) -> np.ndarray:
        """Per-muscle weights as a (k,) array (resolving a name mapping as Problem does)."""
        if self.weights is None:
            return np.ones(self.muscle_idx.shape[0])
        return self.problem(0).weight_vector() if len(self) else _as_vec(self.weights)

    def structure_key(self) -> tuple:
        """:meth:`Problem.structure_key` of every frame (see :meth:`check`)."""
        return self.problem(0).structure_key()

    # ------------------------------------------------------------------ validation
    def check(self) -> "ProblemBatch":
        """Validate shapes (vectorised) and every frame's numbers; return self.

        Raises ProblemError naming the field, and the frame (with :meth:`Problem.check`'s
        message for it) where a value is at fault.
        """
        if self.A.ndim != 3:
            raise ProblemError(f"ProblemBatch.A has shape {self.A.shape}; expected (N, m, n)")
        N, m, n = self.A.shape
        k = self.muscle_idx.shape[0]
        want = dict(b=(N, m), lb=(N, n), ub=(N, n), scale=(N, k), passive=(N, k))
        if self.cone is not None:
            if self.cone_idx is None:
                raise ProblemError("ProblemBatch.cone is given without cone_idx (the variables it acts on)")
            want["cone"] = (N, 3, self.cone_idx.shape[0])
        for f, shp in want.items():
            if getattr(self, f).shape != shp:
                raise ProblemError(f"ProblemBatch.{f} has shape {getattr(self, f).shape}; expected {shp} "
                                   f"from A's shape (N, m, n) = {(N, m, n)} and len(muscle_idx) = {k}")
        if self.cone_idx is not None and self.cone_idx.size and (
                self.cone_idx.min() < 0 or self.cone_idx.max() >= n):
            raise ProblemError(f"ProblemBatch.cone_idx has indices outside [0, {n})")
        if N == 0:
            return self
        self.problem(0).check()
        fl, fu = np.isfinite(self.lb), np.isfinite(self.ub)
        diff = (fl != fl[0]).any(axis=1) | (fu != fu[0]).any(axis=1)
        if diff.any():
            j = int(np.flatnonzero(diff)[0])
            i = int(np.flatnonzero((fl[j] != fl[0]) | (fu[j] != fu[0]))[0])
            name = self.names[i] if self.names is not None else f"x{i}"
            raise ProblemError(f"ProblemBatch frame {j}: variable {i} ({name!r}) has a finite bound where "
                               "frame 0 has none, or the reverse; the frames of one batch must share "
                               "the pattern of finite bounds (split the batch there)")
        bad = (~np.isfinite(self.A).all(axis=(1, 2)) | ~np.isfinite(self.b).all(axis=1)
               | np.isnan(self.lb).any(axis=1) | np.isnan(self.ub).any(axis=1)
               | (self.lb > self.ub).any(axis=1) | (self.lb == np.inf).any(axis=1)
               | (self.ub == -np.inf).any(axis=1)
               | ~np.isfinite(self.scale).all(axis=1) | (self.scale <= 0).any(axis=1)
               | ~np.isfinite(self.passive).all(axis=1))
        if self.cone is not None:
            bad |= ~np.isfinite(self.cone).all(axis=(1, 2))
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            try:
                self.problem(j).check()
            except ProblemError as exc:
                raise ProblemError(f"ProblemBatch frame {j}: {exc}") from None
        return self


def _finite(fieldname, v, prob, muscle=False):
    bad = ~np.isfinite(v)
    if bad.any():
        loc = np.argwhere(bad)[0]
        if v.ndim == 2:
            r, c = int(loc[0]), int(loc[1])
            what = f"row {r}, column {c} (variable {prob.var_name(c)!r})"
            if fieldname == "A_eq":
                what = f"row {r} (equation {prob.eq_name(r)!r}), column {c} (variable {prob.var_name(c)!r})"
        else:
            r = int(loc[0])
            if muscle:
                what = f"element {r} (muscle {prob.var_name(int(prob.muscle_idx[r]))!r})"
            elif fieldname == "b_eq":
                what = f"element {r} (equation {prob.eq_name(r)!r})"
            else:
                what = f"element {r}"
        raise ProblemError(f"Problem.{fieldname} has a non-finite value ({v[tuple(loc)]}) at "
                           f"{what}; check the model evaluation of this frame")


def gh_cone_matrix(R_glenoid: np.ndarray, gh_idx: Sequence[int], n: int,
                   theta_max: float, phi_max: float) -> np.ndarray:
    """Cone matrix C (3 x n) of the glenohumeral stability condition.

    With the GH reaction ``F = x[gh_idx]`` (the force the humeral head presses onto the
    glenoid, in the frame the variables use) and the glenoid frame rows
    ``R_glenoid = [n; t1; t2]`` (n: the glenoid direction, from the humeral head into the
    glenoid, so a compressive reaction has ``n . F > 0``), the condition

    .. math:: (t_1 / (n \\tan\\theta_{max}))^2 + (t_2 / (n \\tan\\phi_{max}))^2 \\le 1

    is ``||(C x)[1:]|| <= (C x)[0]`` with ``C x = [n, t1/tan theta_max, t2/tan phi_max]``.
    Angles in radians. The sign convention of ``F`` is the caller's to get right.
    """
    R = np.asarray(R_glenoid, dtype=float)
    C = np.zeros((3, n))
    D = np.diag([1.0, 1.0 / math.tan(theta_max), 1.0 / math.tan(phi_max)]) @ R
    C[:, list(gh_idx)] = D
    return C


def cone_to_polygon(C: np.ndarray, n_facets: int = 32, inscribed: bool = True):
    """Polyhedral approximation of the cone ``||(C x)[1:]|| <= (C x)[0]`` as ``G x <= h``.

    With ``w = C[0] x`` and ``u = C[1:] x``, facet k (normal angle
    ``alpha_k = 2 pi k / N``) is

    .. math:: \\cos\\alpha_k\\,u_1 + \\sin\\alpha_k\\,u_2 \\le \\rho\\,w,
       \\qquad \\rho = \\cos(\\pi/N)\\ \\text{(inscribed)}\\ \\text{or}\\ 1\\ \\text{(circumscribed)}.

    *Inscribed* (default): the regular N-gon with its vertices on the circle
    ``||u|| = w``; every point it admits satisfies the exact cone (conservative), and it
    cuts off at most the relative radius ``1 - cos(pi/N)`` (0.48 % for N = 32, 1.9 %
    for N = 16) in the directions between vertices.
    *Circumscribed*: the N-gon tangent to the circle; it contains the cone and admits
    points up to ``1/cos(pi/N) - 1`` (0.48 % for N = 32) outside it.
    For N >= 3 the rows imply ``w >= 0``.

    Returns
    -------
    G : (N, n) array, h : (N,) zeros
    """
    C = np.asarray(C, dtype=float)
    if C.ndim != 2 or C.shape[0] != 3:
        raise ProblemError(f"cone_to_polygon: C has shape {C.shape}; expected (3, n)")
    if int(n_facets) < 3:
        raise ProblemError(f"cone_to_polygon: n_facets = {n_facets}; need at least 3")
    ca, sa, rho = _facets(int(n_facets), bool(inscribed))
    G = ca * C[1] + sa * C[2] - rho * C[0]
    return G, np.zeros(ca.shape[0])


@functools.lru_cache(maxsize=8)
def _facets(N: int, inscribed: bool):
    """``(cos alpha_k, sin alpha_k)`` as columns and ``rho`` of :func:`cone_to_polygon`
    (read-only; computed once per ``N``: a diagnosed frame asks for them every time)."""
    a = 2.0 * np.pi * np.arange(N) / N
    ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
    ca.setflags(write=False)
    sa.setflags(write=False)
    return ca, sa, (math.cos(math.pi / N) if inscribed else 1.0)
