"""Compiled frame packing: the values of one tick into the bytes of every frame of a kind, in one call."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def pack_into(values, cable, scale, offset, lo, hi, at, nbytes, out) -> int:
    """For each signal slot j: raw = (values[cable[j]] - offset[j]) / scale[j] saturated to [lo[j], hi[j]], else
    rounded half to even (Python's round, np.rint), written little-endian in nbytes[j] bytes (two's complement) at
    out[at[j]:]; values (m,) float64, the slot arrays (n,), out a writable uint8 buffer. Returns -1, or the first slot
    whose value is NaN (out then partly written: the caller does not use it)."""
    for j in range(cable.shape[0]):
        x = (values[cable[j]] - offset[j]) / scale[j]
        if x != x:
            return j
        if x <= lo[j]:
            r = np.int64(lo[j])
        elif x >= hi[j]:
            r = np.int64(hi[j])
        else:
            r = np.int64(np.rint(x))
        k = at[j]
        for b in range(nbytes[j]):
            out[k + b] = (r >> (8 * b)) & 0xFF
    return -1
