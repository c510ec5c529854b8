"""CasADi functions evaluated into preallocated numpy buffers, for the simulation's hot loops.

``Evaluator(fn)(x, ...)`` returns what ``fn(x, ...)`` returns, as numpy arrays, bit for bit (it
runs the same function through casadi's ``Function.buffer``), with about a tenth of the call
overhead: no DM conversion per call. The buffers are the evaluator's state, so each user (and
thread) keeps its own.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class Evaluator:
    """A dense-output casadi.Function with numpy arguments and results (copies, column-major
    shapes as ``fn`` gives them)."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._dense = all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in())) and all(
            fn.sparsity_out(i).is_dense() for i in range(fn.n_out()))
        if self._dense:
            self._buffer, self._eval = fn.buffer()
            for i, a in enumerate(self._args):
                self._buffer.set_arg(i, memoryview(a))
            for i, o in enumerate(self._outs):
                self._buffer.set_res(i, memoryview(o))

    def __call__(self, *args) -> list[np.ndarray]:
        if not self._dense:
            out = self.fn(*args)
            out = out if isinstance(out, (list, tuple)) else [out]
            return [np.asarray(o, float) for o in out]
        for buf, x in zip(self._args, args):
            buf[:] = np.ravel(np.asarray(x, float), order="F")
        self._eval()
        return [o.reshape(shape, order="F").copy() for o, shape in zip(self._outs, self.shapes)]
