"""The CRC-32 MCAP asks for (zlib's polynomial), from ISA-L (`isal`, a maintained binding).

A recording CRCs every frame byte at least once as it is written and once as it is read.
zlib's `crc32` (1.2.13 here) runs at 2-3 GB/s, 39-56 us a 224x224 frame; ISA-L's at ~40 GB/s,
~3 us, and it lets the GIL go, so a recorder's writer thread does not hold up the stepping
one. `crc32_combine` gives the CRC of a concatenation from its parts' (0.4 us), so the data
section's CRC needs no second pass over a chunk's frames. Measured: bench/crc_speed.py.
"""

from isal.isal_zlib import crc32, crc32_combine

__all__ = ["crc32", "crc32_combine"]
