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
# scipy.linalg is imported after the limit, as a command imports it (inside the command): it
# loads scipy's own OpenBLAS, which threadpoolctl's limit, set before, does not reach
PROBE = ("import json, numpy\nfrom threadpoolctl import threadpool_info\n"
         "from app.cli.group import _one_blas_thread\n_one_blas_thread()\n"
         "import scipy.linalg\n"
         "print(json.dumps(sorted(i['num_threads'] for i in threadpool_info()"
         " if i['user_api'] == 'blas')))\n")


def _blas_threads(env: dict) -> list[int]:
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True, timeout=60).stdout
    return json.loads(out)


def test_the_command_limits_blas_to_one_thread_unless_told() -> None:
    """Every BLAS of the process on one thread, numpy's and the one scipy.linalg loads later
    (this venv's wheels bring one each; without the variable set for the libraries loaded
    later scipy's ran OpenBLAS's default, one thread per core: [1, 2] on 2 cores, session 7).
    On a one-core machine the default is one thread too, and the first check cannot fail."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = str(ROOT)
    limited = _blas_threads(env)
    assert limited and set(limited) == {1}
    assert set(_blas_threads({**env, "OPENBLAS_NUM_THREADS": "2"})) == {2}  # the user's choice
