"""Compiled frame packing: the values of one tick into the bytes of every frame of a kind, in one call."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _raw(x: float, lo: float, hi: float) -> np.int64:
    """x saturated to [lo, hi], else rounded half to even (Python's round, np.rint); x not NaN."""
    if x <= lo:
        return np.int64(lo)
    if x >= hi:
        return np.int64(hi)
    return np.int64(np.rint(x))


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
        r = _raw(x, lo[j], hi[j])
        k = at[j]
        for b in range(nbytes[j]):
            out[k + b] = (r >> (8 * b)) & 0xFF
    return -1


@njit(cache=True)
def pack_e2e_into(values, scale, offset, lo, hi, start, mask, counter, counter_start, crc_byte, crc_register, table,
                  out) -> int:
    """An E2E frame (one little-endian bit field) into out (uint8, the frame's length): for each value j, raw as in
    pack_into, its low bits (mask[j]) at bit start[j]; the rolling counter at counter_start; then the CRC-8 SAE J1850
    over every byte but crc_byte, from the register crc_register (the frame id's bytes already run through `table`),
    final XOR 0xFF, into crc_byte. Returns -1, or the first value that is NaN (out then not a frame)."""
    word = np.uint64(0)
    for j in range(values.shape[0]):
        x = (values[j] - offset[j]) / scale[j]
        if x != x:
            return j
        r = _raw(x, lo[j], hi[j])
        word |= np.uint64(r & mask[j]) << np.uint64(start[j])
    word |= np.uint64(counter) << np.uint64(counter_start)
    n = len(out)
    for b in range(n):
        out[b] = (word >> np.uint64(8 * b)) & np.uint64(0xFF)
    crc = crc_register
    for b in range(n):
        if b != crc_byte:
            crc = table[crc ^ out[b]]
    out[crc_byte] = crc ^ 0xFF
    return -1


@njit(cache=True)
def pack_e2e_frames_into(values, cable, scale, offset, lo, hi, start, mask, first, counters, modulo, counter_start,
                         crc_byte, crc_register, base, length, table, out) -> int:
    """Several E2E frames in one call, frame f as pack_e2e_into makes it: its values are the slots first[f] to
    first[f + 1] - 1 (value j is values[cable[j]], values (m,) float64), its rolling counter counters[f] modulo
    modulo[f] at counter_start[f], its CRC byte crc_byte[f] from the register crc_register[f]; its bytes
    out[base[f]:base[f] + length[f]]. Returns -1, or the first slot whose value is NaN (out then not frames)."""
    for f in range(first.shape[0] - 1):
        word = np.uint64(0)
        for j in range(first[f], first[f + 1]):
            x = (values[cable[j]] - offset[j]) / scale[j]
            if x != x:
                return j
            r = _raw(x, lo[j], hi[j])
            word |= np.uint64(r & mask[j]) << np.uint64(start[j])
        word |= np.uint64(counters[f] % modulo[f]) << np.uint64(counter_start[f])
        at, n, k = base[f], length[f], crc_byte[f]
        for b in range(n):
            out[at + b] = (word >> np.uint64(8 * b)) & np.uint64(0xFF)
        crc = crc_register[f]
        for b in range(n):
            if b != k:
                crc = table[crc ^ out[at + b]]
        out[at + k] = crc ^ 0xFF
    return -1


@njit(cache=True)
def unpack_e2e_into(data, scale, offset, start, mask, signed, counter_start, counter_mask, crc_byte, crc_register,
                    table, out) -> int:
    """An E2E frame's data (uint8 buffer, the frame's length) read: each value j, the bits mask[j] at start[j] (two's
    complement where signed[j]) times scale[j] plus offset[j], into out (float64); returns counter * 2 + 1 when the
    CRC (as pack_e2e_into computes it) holds, counter * 2 when it does not."""
    n = len(data)
    word = np.uint64(0)
    for b in range(n):
        word |= np.uint64(data[b]) << np.uint64(8 * b)
    for j in range(out.shape[0]):
        v = np.int64((word >> np.uint64(start[j])) & np.uint64(mask[j]))
        if signed[j] and v > (mask[j] >> 1):
            v -= mask[j] + 1
        out[j] = v * scale[j] + offset[j]
    crc = crc_register
    for b in range(n):
        if b != crc_byte:
            crc = table[crc ^ data[b]]
    counter = np.int64((word >> np.uint64(counter_start)) & np.uint64(counter_mask))
    return counter * 2 + (1 if (crc ^ 0xFF) == data[crc_byte] else 0)


def warm() -> None:
    """Each kernel called once on the argument types the endpoints pass (numba compiles, or loads its cache, at the
    first call: paid here, when an endpoint is made, not inside a real-time loop)."""
    f8, i8 = np.zeros(1), np.zeros(1, np.int64)
    one = np.ones(1)
    pack_into(f8, i8, one, f8, f8, one, i8, np.ones(1, np.int64), bytearray(8))
    pack_e2e_into(f8, one, f8, f8, one, i8, np.ones(1, np.int64), 0, 8, 7, 0xFF, np.zeros(256, np.int64),
                  bytearray(8))
    ones = np.ones(1, np.int64)
    pack_e2e_frames_into(f8, i8, one, f8, f8, one, i8, ones, np.array([0, 1]), i8, 16 * ones, ones, ones, ones, i8,
                         ones, np.zeros(256, np.int64), bytearray(8))
    unpack_e2e_into(bytearray(8), one, f8, i8, np.ones(1, np.int64), np.zeros(1, np.bool_), 8, 15, 7, 0xFF,
                    np.zeros(256, np.int64), np.empty(1))
