"""A record row written in one compiled call: the scalars and vectors of a tick into their columns of the ring's one
float64 block (hil.evaluation.records.Recorder), instead of a numpy assignment per column."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def put_row(flat, base, stride, slot, scalars, vectors):
    """flat[base[i] + slot * stride[i]] = scalars[i] for each scalar (a tuple of floats), then vector j (a tuple of
    float64 (n_j,) arrays) into flat[at:at + n_j], at = base[ns + j] + slot * stride[ns + j], ns = len(scalars)."""
    ns = len(scalars)
    for i in range(ns):
        flat[base[i] + slot * stride[i]] = scalars[i]
    for j in range(len(vectors)):
        v = vectors[j]
        at = base[ns + j] + slot * stride[ns + j]
        for e in range(v.shape[0]):
            flat[at + e] = v[e]


def warm(n_scalars: int, vector_sizes: tuple[int, ...]) -> None:
    """put_row called once with n_scalars floats and vectors of these sizes (compiled, or loaded from numba's cache,
    here and not in the loop: each tuple length is its own compilation)."""
    vectors = tuple(np.zeros(n) for n in vector_sizes)
    flat = np.zeros(n_scalars + sum(vector_sizes))
    at = np.arange(n_scalars + len(vector_sizes), dtype=np.int64)
    put_row(flat, at, np.zeros(len(at), np.int64), 0, (0.0,) * n_scalars, vectors)
