"""Evaluating the compiled geometry library frame by frame straight into numpy arrays.

CasADi's own call path for N frames (a ``map`` of the external function, then ``DM`` to
numpy) spends as long converting 18 x n x N numbers as computing them; here the generated C
function ``geometry(arg, res, iw, w, mem)`` is called through ctypes once per frame with
pointers into preallocated arrays, and the drawing points (an output as large as ``W``)
are not computed (a NULL result pointer skips an output in CasADi's generated code). The
library also carries the model's small ``frame_data`` (joint centres, contact points,
inertias), evaluated the same way: through a CasADi ``map`` it cost 16 us a frame, nearly
all of it converting its ten outputs.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

_int = ctypes.c_longlong  # casadi_int of the generated code


def _nnz(s) -> int:
    """Non-zeros of a CasADi compressed sparsity ``[nrow, ncol, 1]`` (dense) or
    ``[nrow, ncol, colind..., row...]``."""
    ncol = s[1]
    if s[2] == 1:  # a column pointer array starts with 0, so 1 marks the dense form
        return s[0] * ncol
    return s[2 + ncol]


class CompiledFunction:
    """One function of a CasADi-generated library, dense inputs and outputs, evaluated frame
    by frame through ctypes into numpy arrays (what :class:`NativeGeometry` calls)."""

    def __init__(self, lib, name: str):
        f = getattr(lib, name)  # AttributeError: the library has no such function
        f.restype = ctypes.c_int
        # (arg, res, iw, w, mem) as addresses: the per-frame pointer tables are rows of numpy
        # arrays of addresses (one ctypes cast a pointer cost more than a frame's call)
        f.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        self.f, self.name = f, name
        self.n_in, self.n_out = int(getattr(lib, f"{name}_n_in")()), int(getattr(lib, f"{name}_n_out")())
        self.shapes_in = self._shapes(lib, "in", self.n_in)
        self.shapes_out = self._shapes(lib, "out", self.n_out)
        nm = getattr(lib, f"{name}_name_out")
        nm.restype, nm.argtypes = ctypes.c_char_p, [_int]
        self.names_out = [nm(i).decode() for i in range(self.n_out)]
        w = getattr(lib, f"{name}_work")
        w.argtypes = [ctypes.POINTER(_int)] * 4
        sz = [_int() for _ in range(4)]
        w(*[ctypes.byref(x) for x in sz])
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (int(x.value) for x in sz)
        self.iw = (_int * max(self.sz_iw, 1))()
        self.w = np.zeros(max(self.sz_w, 1))

    def _shapes(self, lib, which: str, n: int) -> list:
        """``(nrow, ncol, nnz)`` of each input or output."""
        sp = getattr(lib, f"{self.name}_sparsity_{which}")
        sp.restype = ctypes.POINTER(_int)
        sp.argtypes = [_int]
        out = []
        for i in range(n):
            x = sp(i)
            if not x:
                raise ValueError(f"{self.name}: no sparsity for its {which}put {i}")
            out.append((int(x[0]), int(x[1]), _nnz(x)))
        return out

    def dense(self) -> bool:
        return all(nnz == r * c for r, c, nnz in self.shapes_in + self.shapes_out)

    def run(self, ins: list, outs: list) -> None:
        """Frame ``i`` reads ``ins[j][i]`` and writes ``outs[j][i]`` (C-contiguous arrays of
        N frames, each frame's block in CasADi's column-major order); an output given as
        None is not computed (a NULL result pointer)."""
        n = len(ins[0])
        frame = np.arange(n, dtype=np.uint64)[:, None]
        arg = np.zeros((n, max(self.sz_arg, len(ins))), dtype=np.uint64)
        arg[:, :len(ins)] = (np.array([a.ctypes.data for a in ins], dtype=np.uint64)
                             + frame * np.array([a.strides[0] for a in ins], dtype=np.uint64))
        res = np.zeros((n, max(self.sz_res, len(outs))), dtype=np.uint64)
        given = [j for j, o in enumerate(outs) if o is not None and o.size]
        res[:, given] = (np.array([outs[j].ctypes.data for j in given], dtype=np.uint64)
                         + frame * np.array([outs[j].strides[0] for j in given], dtype=np.uint64))
        a0, r0 = arg.ctypes.data, res.ctypes.data
        da, dr = arg.strides[0], res.strides[0]
        iw, w = ctypes.addressof(self.iw), self.w.ctypes.data
        f = self.f
        for i in range(n):
            if f(a0 + i * da, r0 + i * dr, iw, w, 0):
                raise RuntimeError(f"the compiled {self.name} failed at frame {i}")


class NativeGeometry:
    """The compiled ``geometry`` function of a model, evaluated for many frames, and the
    compiled ``frame_data`` when the library has it (``frame_data`` None otherwise)."""

    def __init__(self, library: str | Path, n_elements: int):
        self.lib = ctypes.CDLL(str(library))
        self.k = n_elements
        self.geometry = CompiledFunction(self.lib, "geometry")  # reads its metadata only
        self._check_shapes(library)
        try:
            fd = CompiledFunction(self.lib, "frame_data")
        except AttributeError:
            fd = None
        self.frame_data = fd if fd is not None and fd.dense() and fd.shapes_in == self.geometry.shapes_in else None

    def _check_shapes(self, library) -> None:
        """Refuse a library whose inputs and outputs are not this model's: it would write past
        the arrays of :meth:`__call__` (a library of another model under the right name)."""
        g = self.geometry
        if g.n_in != 5 or g.n_out != 5:
            raise ValueError(f"{library}: not a musclefit geometry library")
        want_in = [(3, 3, 9)] * 3 + [(1, 1, 1)] * 2
        want_out = [(self.k, 1, self.k), (18, self.k, 18 * self.k), (3, 3, 9), (3, 4, 12)]
        for which, want, have in (("in", want_in, g.shapes_in), ("out", want_out, g.shapes_out)):
            for i, w in enumerate(want):
                if have[i] != w:
                    raise ValueError(f"{library}: its geometry {which}put {i} is not {w[0]} x {w[1]} dense "
                                     f"(a library of another model?)")

    @staticmethod
    def _inputs(R: np.ndarray, elbow: np.ndarray, pronation: np.ndarray) -> list:
        # CasADi matrices are column-major: frame i's R block, transposed, row-major
        Rcm = [np.ascontiguousarray(R[:, b].transpose(0, 2, 1)) for b in range(3)]
        return Rcm + [np.ascontiguousarray(elbow, dtype=float), np.ascontiguousarray(pronation, dtype=float)]

    def __call__(self, R: np.ndarray, elbow: np.ndarray, pronation: np.ndarray) -> dict[str, np.ndarray]:
        """``R`` (N, 3, 3, 3) bone rotations, ``elbow``/``pronation`` (N,): L (N, k), W (N, 18, k),
        origins (N, 3, 3), com (N, 4, 3), as :func:`musclefit.statics.evaluate_geometry`."""
        n = R.shape[0]
        k = self.k
        L = np.empty((n, k))
        Wt = np.empty((n, k, 18))  # column-major 18 x k per frame
        org = np.empty((n, 3, 3))  # column-major 3 x 3: [frame, joint, xyz]
        com = np.empty((n, 4, 3))
        # the drawing points (an output as large as W) are not computed
        self.geometry.run(self._inputs(R, elbow, pronation), [L, Wt, org, com, None])
        return {"L": L, "W": Wt.transpose(0, 2, 1), "origins": org, "com": com}

    def frame_data_of(self, R: np.ndarray, elbow: np.ndarray, pronation: np.ndarray) -> dict[str, np.ndarray]:
        """The compiled ``frame_data`` of N frames: each output an (N, rows, cols) array, as
        :func:`musclefit.statics.frame_data` gives it."""
        fd = self.frame_data
        n = R.shape[0]
        outs = [np.zeros((n, c, r)) for r, c, _ in fd.shapes_out]  # column-major r x c per frame
        fd.run(self._inputs(R, elbow, pronation), outs)
        return {name: o.transpose(0, 2, 1) for name, o in zip(fd.names_out, outs)}
