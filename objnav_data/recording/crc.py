"""CRC-32 (zlib's) of a concatenation from the CRCs of its parts, without reading the bytes again.

MCAP asks for two CRCs over the same frame bytes: a chunk's `uncompressed_crc` and the data
section's. Computing the second from the first costs one combine per chunk (polynomial
arithmetic modulo the CRC-32 polynomial, about 30 microseconds) instead of a second pass over
every frame (50 microseconds per 224x224 frame). Compiled (numba, GIL released) so that a
recorder's writer thread does not hold up the stepping one.
"""

from __future__ import annotations

import numba
import numpy as np

_POLY = 0xEDB88320  # CRC-32 polynomial, bit-reflected: bit 31 holds x**0


@numba.njit(cache=True, nogil=True)
def _multiply(a: int, b: int) -> int:
    """a(x) * b(x) modulo the polynomial, both reflected."""
    product = np.uint32(0)
    a, b = np.uint32(a), np.uint32(b)
    bit = np.uint32(1 << 31)
    while a:
        if a & bit:
            product ^= b
            a ^= bit
        bit >>= np.uint32(1)
        b = (b >> np.uint32(1)) ^ np.uint32(_POLY) if b & np.uint32(1) else b >> np.uint32(1)
    return product


def _powers() -> np.ndarray:
    """x**(2**k) modulo the polynomial for k = 0..31 (x**1 is bit 30 when reflected)."""
    table = [1 << 30]
    for _ in range(31):
        table.append(int(_multiply(table[-1], table[-1])))
    return np.array(table, np.uint32)


_X_POW_2K = _powers()


@numba.njit(cache=True, nogil=True)
def _combine(crc_a: int, crc_b: int, n: int, powers: np.ndarray) -> int:
    result, k = np.uint32(1 << 31), 3  # x**0; shifting over n bytes is x**(8 n) = x**(n * 2**3)
    while n:
        if n & 1:
            result = _multiply(powers[k & 31], result)
        n >>= 1
        k += 1
    return _multiply(result, crc_a) ^ np.uint32(crc_b)


def crc32_combine(crc_a: int, crc_b: int, length_b: int) -> int:
    """`zlib.crc32(a + b)` from `zlib.crc32(a)`, `zlib.crc32(b)` and `len(b)`."""
    return int(_combine(crc_a, crc_b, length_b, _X_POW_2K))
