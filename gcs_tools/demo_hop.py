"""A scripted hop: the plant process in lockstep against a scripted collective input.

Until the autopilot process exists this is the demo: it starts ``heli-sitl --lockstep`` as a
subprocess, becomes its peer over MAVLink/UDP, climbs on the collective, hovers, descends gently
and lands, printing what the plant's navigation solution says once a simulated second.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from autopilot.lib.geodesy import DEFAULT_HOME
from gcs_tools.plant_link import PlantLink
from gcs_tools.procs import start_sitl

HOME = DEFAULT_HOME
# (until t, d_col): climb, let the climb decay, hover, descend at about 0.45 m/s
SCRIPT = ((3.0, 0.2), (9.0, 0.0), (12.0, 0.0), (80.0, -0.02))


def collective(t_s: float) -> float:
    for until, d_col in SCRIPT:
        if t_s < until:
            return d_col
    return 0.0


def run(duration_s: float = 80.0, out=sys.stdout, workdir: Path | None = None) -> dict:
    """Fly the hop; return a summary (max altitude, landed, crashed, wall and sim time)."""
    work = Path(workdir or tempfile.mkdtemp(prefix="heli-demo-"))
    proc, port = start_sitl("--lockstep", params=work / "heli-sitl.parm")
    summary = {"max_alt_m": 0.0, "landed": False, "crashed": False}
    t0 = time.monotonic()
    try:
        with PlantLink(port) as link:
            s = link.hello()
            dt_us = 20_000
            next_print = 0.0
            print(f"heli-sitl on 127.0.0.1:{port}, lockstep at 50 Hz; scripted collective",
                  file=out)
            while s.t_us < duration_s * 1e6:
                t = s.t_us * 1e-6
                s = link.step([0.0, 0.0, 0.0, collective(t)], dt_us)
                alt = s.alt_m - HOME[2]
                summary["max_alt_m"] = max(summary["max_alt_m"], alt)
                if t >= next_print:
                    next_print += 5.0
                    print(f"  t={t:5.1f} s  alt={alt:6.2f} m  climb={-s.vel_ned_mps[2]:5.2f} "
                          f"m/s  d_col={collective(t):+.2f}", file=out)
                if any("CRASH" in x for x in link.statustexts):
                    summary["crashed"] = True
                    break
                truth_alt = (link.truth.alt - HOME[2]) if link.truth is not None else alt
                if t > 20.0 and truth_alt < 0.01 and abs(s.vel_ned_mps[2]) < 0.3:
                    summary["landed"] = True
                    break
            summary["sim_s"] = s.t_us * 1e-6
    finally:
        proc.stop()
    summary["wall_s"] = time.monotonic() - t0
    print(f"{'landed' if summary['landed'] else 'crashed' if summary['crashed'] else 'ended'} "
          f"after {summary['sim_s']:.1f} simulated s in {summary['wall_s']:.1f} wall s; highest "
          f"{summary['max_alt_m']:.1f} m", file=out)
    return summary
