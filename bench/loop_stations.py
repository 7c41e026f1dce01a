"""The LinuxCNC closed loop's plan on the simulated world: map u and power per station set.

``tests/test_linuxcnc.py::test_closed_loop_through_linuxcnc`` calibrates a headless LinuxCNC
three times with the plan of ``loop_setup`` (the demo's plan without its fifth station, 432
stops). The same plan and machine errors (the default bridge CMM with 10× its positioning
errors) are measured here on the simulated world (``drivers.sim.world.World``, served from a
forked child as the demo does, at 10000 × real time, with a Modbus controller instead of
LinuxCNC: LinuxCNC moves the carriages, the tracker and the errors are the same simulation),
mapped as the test maps (``map_session``: degree 3), and per positioning component EXX, EYY,
EZZ at the LinuxCNC table nodes (100 mm pitch over the travel, the reference node left out)
the figures the test's power rests on are printed:

- ``z_before``: max |e₁| / u₁, the test's power check (it asks > 13.5, 3 × its limit 4.5);
- ``u``: the map's RMS u over the nodes, µm;
- ``z_truth``: max |e₁ − true| / u₁, the map against the simulation's truth (|z| < 4.5 at
  the ≤ 40 nodes is the test's limit, false failure ≤ 40 · 6.8e-6 = 2.7e-4, Bonferroni).

Variants: ``test`` (the test's plan, 4 stations) and ``demo`` (the demo's 5 stations: 540
stops), over ``--seeds``. CPU ~5 s a map; figures are printed, never asserted.

Usage: ``.venv/bin/python bench/loop_stations.py [--seeds 1,2,3] [--variant test --variant
demo]``.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

#: The closed loop's machine file with the demo's simulated Modbus controller (LinuxCNC's
#: feed of 40 m/s clamped by the simulator anyway: the moves take simulated time only).
MODBUS = ('kind = "modbus"\nhost = "127.0.0.1"\nport = 5020\ndevice_id = 1\nbase = 0\n'
          'word_order = "big"\nfeed = 250.0\ntimeout = 1.0')


def plan_for(folder: Path, variant: str):
    """The closed loop's plan in ``folder`` (``variant`` "demo": with the fifth station)."""
    from test_linuxcnc import loop_setup

    from app.cli.demo import QUICK_MEASURE
    from procedures.machine import load_machine
    from procedures.plan import starter_plan

    plan_path, model, _, travel = loop_setup(folder)
    machine = folder / "machine.toml"
    machine.write_text(re.sub(r'kind = "linuxcnc"\nfeed = [0-9.]+', MODBUS,
                              machine.read_text()))
    if variant == "demo":
        text = starter_plan(load_machine(machine), machine.name)
        for key, value in QUICK_MEASURE.items():
            text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        plan_path.write_text(text)
    return plan_path, model, travel


def one(variant: str, seed: int) -> dict:
    """One run, map and the figures of :data:`__doc__` for ``variant`` and ``seed``."""
    from rich.console import Console
    from test_linuxcnc import map_session

    from app.cli.run import execute
    from app.compensation import load_map
    from drivers.sim.world import World
    from drivers.sim.world_process import ForkedWorld
    from procedures.plan import load_plan

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        plan_path, model, travel = plan_for(folder, variant)
        plan = load_plan(plan_path)
        world = World(model=model, travel={a.lower(): v for a, v in travel.items()}, seed=seed,
                      time_scale=10000.0)
        with ForkedWorld(world) as served:
            a = served.addresses
            run = execute(plan_path, a.machine_url, a.tracker_url, folder / "s.h5",
                          resume=False, yes=True, operator="bench", force=False,
                          console=Console(quiet=True))
        assert run["status"] == "finished", run
        m, _ = load_map(map_session(folder / "s.h5", plan_path))
        out = {"stations": len(plan.stations), "stops": len(plan.stops()) * len(plan.stations)}
        for axis in "XYZ":
            lo, hi = travel[axis]
            q = np.arange(lo, hi + 1e-9, 100.0)
            e, u = m.component(f"E{axis}{axis}", q)
            ok = u > 0
            true = model.component(f"E{axis}{axis}", q)
            out[axis] = {"z_before": float(np.max(np.abs(e[ok]) / u[ok])),
                         "u_um": float(np.sqrt(np.mean(u[ok] ** 2))) * 1e3,
                         "z_truth": float(np.max(np.abs(e - true)[ok] / u[ok]))}
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--variant", action="append", choices=("test", "demo"))
    args = ap.parse_args()
    for variant in args.variant or ["test", "demo"]:
        for seed in (int(s) for s in args.seeds.split(",")):
            r = one(variant, seed)
            cells = ", ".join(f"{a}: z_before {r[a]['z_before']:6.1f}, u {r[a]['u_um']:.3f} µm, "
                              f"z_truth {r[a]['z_truth']:.2f}" for a in "XYZ")
            print(f"{variant} ({r['stations']} stations, {r['stops']} stops) seed {seed}: "
                  f"{cells}", flush=True)


if __name__ == "__main__":
    main()
