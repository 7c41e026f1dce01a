"""Damaged copies of a file for tests/test_adversarial_io.py.

Light on purpose (numpy only): the forked child of ``test_damaged_sessions_fail_in_one_line``
imports it instead of the test module, whose imports (hypothesis, scipy.stats through
helpers_maps) cost it ~1.5 s of CPU before its first read.
"""

from __future__ import annotations

import numpy as np


def corrupted(raw: bytes, rng: np.random.Generator, variant: int) -> bytes:
    """``raw`` damaged at an offset drawn uniformly from ``rng``: ``variant`` 0 eight random
    bytes, 1 a zeroed 512-byte block, 2 one flipped bit, 3 truncated there."""
    b = bytearray(raw)
    off = int(rng.integers(0, len(b)))
    if variant == 0:  # random bytes
        b[off:off + 8] = rng.integers(0, 256, len(b[off:off + 8]), dtype=np.uint8).tobytes()
    elif variant == 1:  # a zeroed block
        b[off:off + 512] = bytes(len(b[off:off + 512]))
    elif variant == 2:  # one bit
        b[off] ^= 1 << int(rng.integers(0, 8))
    else:  # truncated
        del b[off:]
    return bytes(b)
