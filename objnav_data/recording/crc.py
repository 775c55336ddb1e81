"""CRC-32 (zlib's) of a concatenation from the CRCs of its parts, without reading the bytes again.

MCAP asks for two CRCs over the same frame bytes: a chunk's `uncompressed_crc` and the data
section's. Computing the second from the first costs one combine per chunk (polynomial
arithmetic modulo the CRC-32 polynomial, about 30 microseconds) instead of a second pass over
every frame (50 microseconds per 224x224 frame).
"""

from __future__ import annotations

_POLY = 0xEDB88320  # CRC-32 polynomial, bit-reflected: bit 31 holds x**0


def _multiply(a: int, b: int) -> int:
    """a(x) * b(x) modulo the polynomial, both reflected."""
    product = 0
    bit = 1 << 31
    while a:
        if a & bit:
            product ^= b
            a ^= bit
        bit >>= 1
        b = (b >> 1) ^ _POLY if b & 1 else b >> 1
    return product


def _powers() -> list[int]:
    """x**(2**k) modulo the polynomial for k = 0..31 (x**1 is bit 30 when reflected)."""
    table = [1 << 30]
    for _ in range(31):
        table.append(_multiply(table[-1], table[-1]))
    return table


_X_POW_2K = _powers()


def _x_pow_8n(n: int) -> int:
    """x**(8 n) modulo the polynomial: shifting a CRC over n zero bytes."""
    result, k = 1 << 31, 3  # x**0; 8 n = n * 2**3
    while n:
        if n & 1:
            result = _multiply(_X_POW_2K[k & 31], result)
        n >>= 1
        k += 1
    return result


def crc32_combine(crc_a: int, crc_b: int, length_b: int) -> int:
    """`zlib.crc32(a + b)` from `zlib.crc32(a)`, `zlib.crc32(b)` and `len(b)`."""
    return _multiply(_x_pow_8n(length_b), crc_a) ^ crc_b
