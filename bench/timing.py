"""What the bench scripts share: the best of repeated CPU timings."""

from __future__ import annotations

import time


def best(f, repeat: int) -> float:
    """The smallest CPU time (s, this process) of ``repeat`` calls of ``f``."""
    times = []
    for _ in range(repeat):
        start = time.process_time()
        f()
        times.append(time.process_time() - start)
    return min(times)
