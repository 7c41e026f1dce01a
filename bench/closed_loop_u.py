"""Monte Carlo of the closed loop's u (review 2, finding 25): is the stated u of "what the
tables leave as a re-check map shows it" honest?

Usage: ``python3 bench/closed_loop_u.py [FIRST LAST]`` (default 0 24) runs, for each k, the
plan of tests/test_closed_loop.py on the simulated machine (seed 1000 + 2k), exports its
LinuxCNC tables, loads them into the simulator, runs and maps again (seed 1001 + 2k), and prints
one JSON line: the predicted and re-checked datum-free RMS and max with their 1σ and
z = (predicted − re-checked) / √(u_pred² + u_re²). An honest u gives z of standard deviation 1.
About 5 CPU-seconds per k; run it under ``nice -n 19``.

Measured (24 pairs, 2026-12-22): z_rms mean 0.01, sd 1.04 (spread of the difference 0.089 µm
against a median u_c of 0.084 µm); z_max mean 0.07, sd 0.90 (spread 0.276 µm); largest |z| 2.2;
3 pairs with a map whose fit the 5 % test rejects (u with the lack of fit, larger).
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_closed_loop import RECHECK, run, volmap


def one(root: Path, k: int) -> dict:
    first = run(root / "a", 1000 + 2 * k)
    stated = RECHECK.search(volmap("export", first, "--format", "linuxcnc", "-o", root / "lc"))
    rms, u_rms, peak, u_peak = (float(v) * 1e-3 for v in stated.groups())
    run(root / "b", 1001 + 2 * k, root / "lc" / "ini-snippet.ini")
    z = json.loads((root / "b" / "s.map" / "summary.json").read_text())["datum"]
    row = {"k": k, "rms": rms, "u_rms": u_rms / 2, "max": peak, "u_max": u_peak / 2,
           "rms_b": z["datum_free_rms_mm"], "u_rms_b": z["datum_free_u_rms_mm"],
           "max_b": z["datum_free_max_mm"], "u_max_b": z["datum_free_u_max_mm"]}
    for key in ("rms", "max"):
        row[f"z_{key}"] = (row[key] - row[f"{key}_b"]) / float(np.hypot(row[f"u_{key}"],
                                                                         row[f"u_{key}_b"]))
    return row


if __name__ == "__main__":
    first, last = (int(v) for v in sys.argv[1:3]) if len(sys.argv) >= 3 else (0, 24)
    for k in range(first, last):
        root = Path(tempfile.mkdtemp(prefix="volmap-loop-"))
        try:
            print(json.dumps(one(root, k)), flush=True)
        finally:
            shutil.rmtree(root, ignore_errors=True)
