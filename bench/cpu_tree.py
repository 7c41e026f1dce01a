"""CPU time of a command and of every process it starts, orphaned ones included.

Usage: ``python3 bench/cpu_tree.py COMMAND [ARGS...]`` prints user, system and wall seconds.

``/usr/bin/time`` counts only the children that were waited for. Chromium's zygotes, and the
renderers they reap, are orphaned when the browser exits (init reaps them), so their CPU — most
of a page's — is missing from ``time``'s figure. This process makes itself a child subreaper
(``prctl(PR_SET_CHILD_SUBREAPER)``, Linux): orphaned descendants are reparented to it and it
reaps them all, so its children's resource usage holds every process of the tree.
"""

from __future__ import annotations

import ctypes
import os
import resource
import sys
import time

PR_SET_CHILD_SUBREAPER = 36


def become_subreaper() -> None:
    """Make this process the reaper of its orphaned descendants (Linux)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_CHILD_SUBREAPER)")


def run_tree(argv: list[str]) -> tuple[int | None, float, float]:
    """Run ``argv`` and wait until no descendant is left (after :func:`become_subreaper`:
    orphaned ones included); (its exit status, user s, system s of the whole tree)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    pid = os.fork()
    if pid == 0:
        try:
            os.execvp(argv[0], argv)
        finally:
            os._exit(127)
    status = None
    while True:  # until no descendant is left
        try:
            done, code = os.wait()
        except ChildProcessError:
            break
        if done == pid:
            status = os.waitstatus_to_exitcode(code)
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return status, use.ru_utime - before.ru_utime, use.ru_stime - before.ru_stime


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    become_subreaper()
    start = time.monotonic()
    status, user, system = run_tree(argv)
    print(f"cpu_tree: user {user:.1f} s, sys {system:.1f} s, "
          f"total {user + system:.1f} s CPU; wall {time.monotonic() - start:.1f} s; "
          f"exit status {status}", file=sys.stderr)
    return status if status is not None else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
