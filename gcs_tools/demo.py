"""``heli-gcs demo``: the whole system in one command.

Starts the plant (``heli-sitl``) and the autopilot (``heli-autopilot``) as subprocesses on free
loopback ports, connects this ground station, uploads the shipped double circle, arms, starts the
mission, optionally injects a fault through the plant's FLT_ parameters, waits for the landing and
shuts everything down (Ctrl-C too). Lockstep by default: a flight of minutes takes seconds.
"""

from __future__ import annotations

import concurrent.futures
import re
import sys
import tempfile
import time
from pathlib import Path

from gcs_tools import mission_files
from gcs_tools.gcs import GroundStation
from gcs_tools.procs import launch, resolve_rerun

HOME = mission_files.DEFAULT_HOME


def parse_fault(text: str) -> tuple[str, float, float]:
    """'xu=3.0@5' -> ('xu', 3.0, 5.0): fault NAME to VALUE at S seconds after mission start."""
    m = re.fullmatch(r"([a-z]+)=([-+0-9.eE]+)(?:@([0-9.]+))?", text.strip())
    if not m:
        raise ValueError(f"fault {text!r}: expected NAME=VALUE[@SECONDS], e.g. xu=3.0@5")
    return m.group(1), float(m.group(2)), float(m.group(3) or 0.0)


def estimates(gs: GroundStation) -> str:
    """'Xu -0.051+-0.020  Zcol ...' from the autopilot's NAMED_VALUE_FLOAT estimates."""
    nv = gs.named_values
    out = []
    for name, key in (("Xu", "XU"), ("Zcol", "ZCOL"), ("Ncol", "NCOL"), ("Ac", "AC"),
                      ("Alon", "ALON")):
        v, sd = nv.get((1, f"{key}_EST")), nv.get((1, f"{key}_SD"))
        if v is not None and sd is not None:
            out.append(f"{name} {v:.3g}+-{sd:.2g}")
    return "  ".join(out)


def run(speed_mps: float = 2.0, fault: str | None = None, lockstep: bool = True,
        workdir: Path | None = None, out=sys.stdout, rerun: str = "off",
        rerun_id: str | None = None) -> dict:
    work = Path(workdir or tempfile.mkdtemp(prefix="heli-demo-"))
    work.mkdir(parents=True, exist_ok=True)
    rerun = resolve_rerun(rerun, work)
    flt = parse_fault(fault) if fault else None
    wall0 = time.monotonic()
    with launch(work, lockstep=lockstep, rerun=rerun, rerun_id=rerun_id) as gs:
        port, gport = gs.processes["plant_port"], gs.processes["gcs_port"]
        items = mission_files.double_circle(*HOME, speed_mps=speed_mps)
        print(f"plant 127.0.0.1:{port}, autopilot -> ground station 127.0.0.1:{gport}"
              f" ({'lockstep' if lockstep else 'real time'}); work dir {work}", file=out)
        if rerun != "off":
            print(f"flight view: rerun {rerun}, recording {gs.processes['rerun_id']}", file=out)
        gs.mission.upload(items)
        print(f"uploaded the double circle: {len(items) - 1} items at {speed_mps:g} m/s",
              file=out)
        gs.action.arm()
        gs.mission.start()
        if flt is not None:
            name, value, at = flt
            t0 = gs.telemetry.vehicle_time_s() or 0.0
            gs.faults.inject(name, value, at_s=t0 + at)
            print(f"fault {name} -> {value:g} at t = {t0 + at:.1f} s", file=out)
        last = [None]

        def progress(seq: int, dist: float | None) -> None:
            vt = gs.telemetry.vehicle_time_s() or 0.0
            if last[0] is None or vt - last[0] >= 10.0:
                last[0] = vt
                pos = gs.last("GLOBAL_POSITION_INT", component=1)
                alt = pos.relative_alt / 1000 if pos else float("nan")
                print(f"  t={vt:6.1f} s  item {seq:2d}/{len(items) - 1}  alt "
                      f"{alt:5.1f} m  {estimates(gs)}", file=out, flush=True)

        gs.mission.wait_complete(timeout_s=3000, progress=progress,
                                 last_seq=len(items) - 1)
        crashed = any("CRASH" in t for _, _, _, t in gs.statustexts)
        faults = [t for _, _, _, t in gs.statustexts if t.startswith("FAULT")]
        summary = {
            "completed": not crashed, "crashed": crashed,
            "sim_s": gs.telemetry.vehicle_time_s(), "wall_s": time.monotonic() - wall0,
            "faults_reported": faults, "estimates": estimates(gs),
        }
    print(f"{'landed' if not crashed else 'CRASHED'}: {summary['sim_s']:.1f} simulated s in "
          f"{summary['wall_s']:.1f} wall s; {summary['estimates']}", file=out)
    for f in faults:
        print(f"  reported: {f}", file=out)
    if rerun.startswith("save="):
        print(f"flight view saved: open it with  rerun {rerun[5:]}", file=out)
    return summary


def run_fleet(n: int, speed_mps: float = 2.0, lockstep: bool = True,
              workdir: Path | None = None, out=sys.stdout) -> dict:
    """The double circle on N vehicles at once (system ids 1..N, one ground station): uploaded
    to each, each armed and started, then waited for; a line per vehicle as it lands."""
    from gcs_tools.procs import MAX_VEHICLES, launch_fleet

    if not 1 <= n <= MAX_VEHICLES:
        raise ValueError(f"--vehicles {n} out of range (1..{MAX_VEHICLES})")
    work = Path(workdir or tempfile.mkdtemp(prefix="heli-fleet-"))
    wall0 = time.monotonic()
    items = mission_files.double_circle(*HOME, speed_mps=speed_mps)
    results: dict[int, dict] = {}
    with launch_fleet(work, n, lockstep=lockstep) as fleet:
        print(f"{n} vehicles (system ids 1..{n}) -> ground station 127.0.0.1:{fleet.gcs_port}"
              f" ({'lockstep' if lockstep else 'real time'}); work dir {work}", file=out)
        for v in fleet.vehicles.values():
            v.mission.upload(items)
        for v in fleet.vehicles.values():
            v.action.arm()
        with concurrent.futures.ThreadPoolExecutor(n) as pool:  # each lands in its own time
            waits = {}
            for sysid, v in fleet.vehicles.items():
                v.mission.start()
                waits[sysid] = pool.submit(v.mission.wait_complete, timeout_s=3000,
                                           last_seq=len(items) - 1)
            for w in waits.values():
                w.result()
        for sysid, v in fleet.vehicles.items():
            texts = v.statustexts_since(0.0)
            crashed = any("CRASH" in t for t in texts)
            results[sysid] = {"completed": not crashed, "sim_s": v.telemetry.vehicle_time_s(),
                              "estimates": estimates(v)}
            print(f"  vehicle {sysid}: {'landed' if not crashed else 'CRASHED'} at t = "
                  f"{results[sysid]['sim_s']:.1f} s; {results[sysid]['estimates']}", file=out,
                  flush=True)
    wall = time.monotonic() - wall0
    print(f"{sum(r['completed'] for r in results.values())}/{n} landed in {wall:.1f} wall s",
          file=out)
    return {"completed": all(r["completed"] for r in results.values()), "vehicles": results,
            "wall_s": wall}
