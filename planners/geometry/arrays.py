"""The one array layout the compiled (numba) kernels of the planner step are specialised for."""

from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["kernel_array"]


def kernel_array(a: object, dtype: DTypeLike = np.float64) -> np.ndarray:
    """``a`` as a C-contiguous, writable ``dtype`` array, copied only when it is not one.

    numba compiles a separate version of a kernel for every array layout it meets, read-only
    arrays included (a view of a simulator's frame, a broadcast): that compile, 0.2-0.5 s,
    would land in a planner step after the warm-up. Every kernel input goes through here.
    """
    return np.require(a, dtype=dtype, requirements=("C_CONTIGUOUS", "WRITEABLE"))
