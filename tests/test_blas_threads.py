"""``volmap`` runs its BLAS on one thread unless OPENBLAS_NUM_THREADS says otherwise
(app/cli/group.py ``_one_blas_thread``: OpenBLAS's spin-waiting threads cost the demo about
a third more CPU on busy cores)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBE = ("import json, numpy\nfrom threadpoolctl import threadpool_info\n"
         "from app.cli.group import _one_blas_thread\n_one_blas_thread()\n"
         "print(json.dumps([i['num_threads'] for i in threadpool_info()"
         " if i['user_api'] == 'blas']))\n")


def _blas_threads(env: dict) -> list[int]:
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True, timeout=60).stdout
    return json.loads(out)


def test_the_command_limits_blas_to_one_thread_unless_told() -> None:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = str(ROOT)
    assert _blas_threads(env) == [1]
    assert _blas_threads({**env, "OPENBLAS_NUM_THREADS": "2"}) == [2]  # the user's choice
