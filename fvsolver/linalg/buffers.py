"""Taking a sparse matrix's arrays over, to cut them to size in place.

The oxygen stage builds its matrices in arrays longer than their final contents
(duplicates merged, entries moved out) and cuts them with ``ndarray.resize`` (a realloc:
no second copy while both sizes would be alive).  numpy resizes only an array nothing else
refers to, so the frame that cuts an array must hold the only reference to it: a matrix
whose arrays are to be cut hands them over with :func:`take_arrays`.  Under a tracer or a
profiler (a debugger, coverage, cProfile) the interpreter holds more references and the
resize is refused; each call site then copies the part kept (the same results, with the
copy's memory).
"""

from __future__ import annotations

import numpy as np


def _owner(a: np.ndarray) -> np.ndarray:
    """The array owning a's buffer when a is a whole view of it (scipy's sparse matrices hold
    views of the arrays they are built from), else a."""
    b = a.base
    if (isinstance(b, np.ndarray) and b.flags.owndata and b.dtype == a.dtype
            and b.shape == a.shape and b.ctypes.data == a.ctypes.data):
        return b
    return a


def take_arrays(M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, indices, data) of the CSR matrix M, which gives them up: M is left without
    arrays and must not be used after, and the caller holds the only references (to the
    arrays owning the buffers, where M held whole views of them)."""
    arrays = tuple(_owner(a) for a in (M.indptr, M.indices, M.data))
    M.indptr = M.indices = M.data = None
    return arrays
