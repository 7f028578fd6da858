"""Evaluating the compiled geometry library frame by frame straight into numpy arrays.

CasADi's own call path for N frames (a ``map`` of the external function, then ``DM`` to
numpy) spends as long converting 18 x n x N numbers as computing them; here the generated C
function ``geometry(arg, res, iw, w, mem)`` is called through ctypes once per frame with
pointers into preallocated arrays, and the drawing points (an output as large as ``W``)
are not computed (a NULL result pointer skips an output in CasADi's generated code).
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

_int = ctypes.c_longlong  # casadi_int of the generated code
_dbl_p = ctypes.POINTER(ctypes.c_double)


def _nnz(s) -> int:
    """Non-zeros of a CasADi compressed sparsity ``[nrow, ncol, 1]`` (dense) or
    ``[nrow, ncol, colind..., row...]``."""
    ncol = s[1]
    if s[2] == 1:  # a column pointer array starts with 0, so 1 marks the dense form
        return s[0] * ncol
    return s[2 + ncol]


class NativeGeometry:
    """The compiled ``geometry`` function of a model, evaluated for many frames."""

    def __init__(self, library: str | Path, n_elements: int):
        self.lib = ctypes.CDLL(str(library))
        self.k = n_elements
        self._check_shapes(library)
        f = self.lib.geometry
        f.restype = ctypes.c_int
        # (arg, res, iw, w, mem) as addresses: the per-frame pointer tables are rows of numpy
        # arrays of addresses (one ctypes cast a pointer cost more than a frame's call)
        f.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        self.f = f
        w = self.lib.geometry_work
        w.argtypes = [ctypes.POINTER(_int)] * 4
        sz = [_int() for _ in range(4)]
        w(*[ctypes.byref(s) for s in sz])
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (int(s.value) for s in sz)
        self.iw = (_int * max(self.sz_iw, 1))()
        self.w = np.zeros(max(self.sz_w, 1))

    def _check_shapes(self, library) -> None:
        """Refuse a library whose inputs and outputs are not this model's: it would write past
        the arrays of :meth:`__call__` (a library of another model under the right name)."""
        lib = self.lib
        if int(lib.geometry_n_in()) != 5 or int(lib.geometry_n_out()) != 5:
            raise ValueError(f"{library}: not a musclefit geometry library")
        want_in = [(3, 3, 9)] * 3 + [(1, 1, 1)] * 2
        want_out = [(self.k, 1, self.k), (18, self.k, 18 * self.k), (3, 3, 9), (3, 4, 12)]
        for which, want in (("in", want_in), ("out", want_out)):
            sp = getattr(lib, f"geometry_sparsity_{which}")
            sp.restype = ctypes.POINTER(_int)
            sp.argtypes = [_int]
            for i, (nrow, ncol, nnz) in enumerate(want):
                s = sp(i)
                if not s or (s[0], s[1]) != (nrow, ncol) or _nnz(s) != nnz:
                    raise ValueError(f"{library}: its geometry {which}put {i} is not {nrow} x {ncol} dense "
                                     f"(a library of another model?)")

    def __call__(self, R: np.ndarray, elbow: np.ndarray, pronation: np.ndarray) -> dict[str, np.ndarray]:
        """``R`` (N, 3, 3, 3) bone rotations, ``elbow``/``pronation`` (N,): L (N, k), W (N, 18, k),
        origins (N, 3, 3), com (N, 4, 3), as :func:`musclefit.statics.evaluate_geometry`."""
        n = R.shape[0]
        k = self.k
        # CasADi matrices are column-major: frame i's R block, transposed, row-major
        Rcm = [np.ascontiguousarray(R[:, b].transpose(0, 2, 1)) for b in range(3)]
        el = np.ascontiguousarray(elbow, dtype=float)
        pr = np.ascontiguousarray(pronation, dtype=float)
        L = np.empty((n, k))
        Wt = np.empty((n, k, 18))  # column-major 18 x k per frame
        org = np.empty((n, 3, 3))  # column-major 3 x 3: [frame, joint, xyz]
        com = np.empty((n, 4, 3))
        # per frame i, the pointer tables CasADi's function reads: arg[j] = input j of frame i,
        # res[j] = output j of frame i (res[4], the drawing points, NULL: not computed)
        ins = [a.ctypes.data for a in Rcm] + [el.ctypes.data, pr.ctypes.data]
        steps_in = [72, 72, 72, 8, 8]
        outs = [L, Wt, org, com]
        frame = np.arange(n, dtype=np.uint64)[:, None]
        arg = np.zeros((n, max(self.sz_arg, 5)), dtype=np.uint64)
        arg[:, :5] = np.array(ins, dtype=np.uint64) + frame * np.array(steps_in, dtype=np.uint64)
        res = np.zeros((n, max(self.sz_res, 5)), dtype=np.uint64)
        res[:, :4] = (np.array([o.ctypes.data for o in outs], dtype=np.uint64)
                      + frame * np.array([o.strides[0] for o in outs], dtype=np.uint64))
        a0, r0 = arg.ctypes.data, res.ctypes.data
        da, dr = arg.strides[0], res.strides[0]
        iw, w = ctypes.addressof(self.iw), self.w.ctypes.data
        f = self.f
        for i in range(n):
            if f(a0 + i * da, r0 + i * dr, iw, w, 0):
                raise RuntimeError(f"the compiled geometry failed at frame {i}")
        return {"L": L, "W": Wt.transpose(0, 2, 1), "origins": org, "com": com}
