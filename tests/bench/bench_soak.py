"""Soak: one simulated hour of repeated missions, faults injected at random times.

    python tests/bench/bench_soak.py [--sim-s 3600] [--seed 7]
                                     [--between clear|reboot] [--json F]

Three real processes (heli-sitl, heli-autopilot and this ground station, gcs_tools.procs.launch,
lockstep, loopback UDP on free ports) fly the double circle again and again at a speed drawn from
``--speeds`` until ``--sim-s`` simulated seconds have passed. Each mission may get a model fault
the vehicle is expected to survive (Xu, Ac or the collective's effectiveness stepped at a random
time; kept to the end of the mission) and, now and then, a sensor fault (a bias or a freeze of one
navigation channel, cleared by the ground station 5-15 s later). Every draw comes from one seeded
numpy Generator (``--seed``). Between missions the faults are cleared (FLT_*_EN / _MODE = 0);
``--between reboot`` also restarts the simulation (the autopilot then rebuilds its estimator),
the default ``clear`` keeps the processes' state, so the estimator carries what it learnt into the
next mission. A crash is recorded and the simulation restarted (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
param1 = 1 to component 25); a mission that does not finish in time is landed (NAV_LAND), else
the simulation is restarted; the soak goes on.

Reported (a table, and all of it as JSON with --json): per mission the speed, the faults, the
outcome (completed / crashed / timed out), the autopilot's FAULT and sensor-fault STATUSTEXTs
(a FAULT naming no parameter of a model fault in force counts as unexpected: a false report), the
rms distance of the true position (SIM_STATE) to the path; over the run the resident memory
(VmRSS) of the plant, the autopilot and this ground station sampled every simulated minute (start,
end, max, growth per simulated hour: least-squares slope after the first ten minutes), the
autopilot's cycles and overruns and the plant's dropped datagrams and rejected commands (their
exit summaries), wall time and real-time factor. A benchmark: it prints, it asserts nothing.
Per sensor fault: the seconds from its onset to the autopilot naming its reading ("EKF: sensor
fault N (freeze)"), and how many were named within 1 s.

Measured, ``--sim-s 2400 --seed 23`` (18 missions, all completed, 17 FAULT reports, none
false): on 17a1899 (the check kept a reading found faulty for good) the u bias of mission 6
was named in 0.42 s, mission 16's north freeze never (no report; 3.52 m rms, 15.1 m max off
the path); with the check re-armed both, in 0.62 and 0.20 s (0.20 m rms, 0.47 m max).
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import json
import math
import os
import re
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.geodesy import geodetic_to_ned
from autopilot.mission import Mission, path_error_m
from gcs_tools import mission_files
from gcs_tools.gcs import PLANT_COMPID, GcsError
from gcs_tools.plant_link import sim_state_geodetic
from gcs_tools.procs import AHRS_HEALTHY, launch
from gcs_tools.report.flights.watch import FAULTED

HOME = mission_files.DEFAULT_HOME
AP_SUMMARY = re.compile(r"stopped after (\d+) cycles, (\d+) overruns")
SITL_SUMMARY = re.compile(r"stopped at t=([\d.]+) s; received (\d+) messages, dropped (\d+) "
                          r"datagrams .*rejected (\d+) commands")
# model faults by name: (low, high) of the faulted value (the nominal hover values are Xu -0.05,
# Ac 0.64, col 1); the dissertation's cases are Xu 3 and 2.5 (at 0.5 m/s), Ac 5, col 0.05. At
# 1-2 m/s an Xu step to 2-3 on the circle is survived or not depending on where it hits (in
# process, fault at 45 s: Xu 2 crashed at 1.5 m/s, survived at 1 and 2 m/s; Xu 3 crashed at 1
# and 1.5 m/s), Xu up to 1.5 was survived in every probe at 1, 1.5 and 2 m/s: hence 0.5-1.5.
MODEL_FAULTS = {"xu": (0.5, 1.5), "ac": (2.0, 5.0), "col": (0.3, 0.8)}
FAULT_KIND = {"xu": "Xu", "ac": "Ac", "alon": "Alon", "col": "col"}  # -> FAULTED's keys
SENSOR_FAULTS = (("su", "bias:1.0"), ("sv", "bias:1.0"), ("sn", "freeze"), ("se", "freeze"))
P_MODEL, P_SENSOR = 0.7, 0.3  # chance a mission gets a model / a sensor fault
TYPES = ["SIM_STATE", "STATUSTEXT", "MISSION_ITEM_REACHED", "EXTENDED_SYS_STATE", "HEARTBEAT",
         "SYS_STATUS", "SYSTEM_TIME", "ATTITUDE"]
STALL_WALL_S = 30.0  # the vehicle's clock standing still this long (wall): a hang


def rss_kb(pid: int) -> int | None:
    """VmRSS of a process in kB (None if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def mission_length_s(speed: float) -> float:
    """Roughly how long the double circle takes (two loops of 10 m, takeoff and landing)."""
    return 4 * math.pi * 10.0 / speed + 60.0


@dataclass
class Fault:
    name: str
    value: float | str
    at_s: float  # after MISSION_START
    clear_after_s: float | None = None  # sensor faults: cleared by the ground station

    def label(self) -> str:
        v = f"{self.value:.2f}" if isinstance(self.value, float) else self.value
        dur = "" if self.clear_after_s is None else f"/{self.clear_after_s:.0f}s"
        return f"{self.name}={v}@{self.at_s:.0f}s{dur}"


@dataclass
class MissionRecord:
    index: int
    speed_mps: float
    faults: list[Fault]
    outcome: str = ""  # completed | crashed | timed out | hung | error
    sim_s: float = 0.0  # MISSION_START to the end
    wall_s: float = 0.0
    fault_reports: list[str] = field(default_factory=list)  # the autopilot's FAULT ... texts
    sensor_reports: list[str] = field(default_factory=list)  # EKF: sensors disagree ...
    false_sensor_reports: int = 0  # of those, outside every sensor fault (onset to clear + 5 s)
    # EKF: sensor fault X (mode) ...: the reading named, as "t reading mode" (t after
    # MISSION_START), and of the injected sensor faults, the seconds from onset to their reading
    # being named (None: not named before it was cleared)
    sensor_named: list[str] = field(default_factory=list)
    sensor_delays_s: list[float | None] = field(default_factory=list)
    # FAULT texts naming no parameter of a model fault injected before them (a false report)
    unexpected_fault_reports: int = 0
    crash: str = ""
    rms_path_error_m: float | None = None
    max_path_error_m: float | None = None
    recovery: str = ""  # what was done after it
    error: str = ""


def plan_mission(rng: np.random.Generator, index: int, speeds: list[float]) -> MissionRecord:
    speed = float(rng.choice(speeds))
    dur = mission_length_s(speed)
    faults: list[Fault] = []
    if rng.random() < P_MODEL:
        name = str(rng.choice(list(MODEL_FAULTS)))
        lo, hi = MODEL_FAULTS[name]
        faults.append(Fault(name, float(rng.uniform(lo, hi)), float(rng.uniform(10.0,
                                                                                0.6 * dur))))
    if rng.random() < P_SENSOR:
        name, value = SENSOR_FAULTS[int(rng.integers(len(SENSOR_FAULTS)))]
        faults.append(Fault(name, value, float(rng.uniform(20.0, 0.7 * dur)),
                            float(rng.uniform(5.0, 15.0))))
    return MissionRecord(index, speed, faults)


class Hung(RuntimeError):
    pass


class Soak:
    """One launch of the three processes; flies missions until the simulated time is up."""

    def __init__(self, gs, w, args, log) -> None:
        self.gs, self.w, self.args, self.log = gs, w, args, log
        self.pids = {"sitl": gs.processes["sitl"].popen.pid,
                     "autopilot": gs.processes["autopilot"].popen.pid, "gcs": os.getpid()}
        self.sim_total = 0.0  # simulated seconds the plant has advanced (over restarts)
        self._last_vt: float | None = gs.telemetry.vehicle_time_s()
        self._last_change = time.monotonic()
        self.memory: list[dict] = []  # {sim_s, wall_s, sitl, autopilot, gcs} in kB
        self._next_sample = 0.0
        self.wall0 = time.monotonic()
        self.restarts = 0
        self._sample()

    # -- the message pump: simulated time, memory samples, hang detection -------------------
    def _sample(self) -> None:
        row = {"sim_s": round(self.sim_total, 1), "wall_s": round(time.monotonic() - self.wall0,
                                                                  1)}
        row.update({k: rss_kb(p) for k, p in self.pids.items()})
        self.memory.append(row)
        self._next_sample += 60.0

    def _tick(self) -> None:
        vt = self.gs.telemetry.vehicle_time_s()
        now = time.monotonic()
        if vt is not None and vt != self._last_vt:
            if self._last_vt is not None and vt > self._last_vt:
                self.sim_total += vt - self._last_vt
            self._last_vt = vt  # back in time: the simulation restarted
            self._last_change = now
        elif now - self._last_change > STALL_WALL_S:
            for k in ("sitl", "autopilot"):
                rc = self.gs.processes[k].popen.poll()
                if rc is not None:
                    raise Hung(f"{k} exited with {rc}")
            raise Hung(f"the vehicle's clock stood still at {vt} s for {STALL_WALL_S:g} wall s")
        while self.sim_total >= self._next_sample:
            self._sample()

    def get(self, timeout_s: float = 0.5):
        m = self.w.get(timeout_s)
        self._tick()
        return m

    def wait_for(self, pred, wall_timeout_s: float):
        """The first message satisfying pred (None after wall_timeout_s), pumping meanwhile."""
        deadline = time.monotonic() + wall_timeout_s
        while time.monotonic() < deadline:
            m = self.get(min(0.5, max(0.0, deadline - time.monotonic())))
            if m is not None and pred(m):
                return m
        return None

    def vt(self) -> float:
        return self.gs.telemetry.vehicle_time_s() or 0.0

    # -- one mission ------------------------------------------------------------------------
    def arm(self, tries: int = 20) -> None:
        last = None
        for _ in range(tries):
            try:
                self.gs.action.arm()
                return
            except GcsError as e:
                last = e
            self.wait_for(lambda m: m.get_type() == "SYS_STATUS" and m.get_srcComponent() == 1,
                          5.0)
        raise GcsError(f"arming refused {tries} times: {last}")

    def fly(self, rec: MissionRecord) -> None:
        gs = self.gs
        items = mission_files.double_circle(*HOME, speed_mps=rec.speed_mps)
        mission = Mission.from_items(items, *HOME)
        last_seq = len(items) - 1
        wall0 = time.monotonic()
        gs.mission.upload(items)
        self.arm()
        t0 = self.vt()
        gs.mission.start()
        pending = []  # (clear at vehicle s, name)
        for f in rec.faults:
            gs.faults.inject(f.name, f.value, at_s=t0 + f.at_s)
            if f.clear_after_s is not None:
                pending.append((t0 + f.at_s + f.clear_after_s, f.name))
        timeout = 2.5 * mission_length_s(rec.speed_mps) + 60.0
        truth = []
        reached = False
        while True:
            m = self.get()
            vt = self.vt()
            for item in [p for p in pending if vt >= p[0]]:
                gs.faults.clear(item[1])
                pending.remove(item)
            if vt - t0 > timeout:
                rec.outcome = "timed out"
                break
            if m is None:
                continue
            t, comp = m.get_type(), m.get_srcComponent()
            if t == "SIM_STATE":
                truth.append(sim_state_geodetic(m))
            elif t == "STATUSTEXT":
                text = m.text
                ts = vt - t0
                if comp == 1 and text.startswith("FAULT "):
                    rec.fault_reports.append(f"{ts:.0f}s {text}")
                    param = text[6:].split(":")[0]
                    if not any(f.clear_after_s is None and f.at_s <= ts
                               and param in FAULTED[FAULT_KIND[f.name]] for f in rec.faults):
                        rec.unexpected_fault_reports += 1
                elif comp == 1 and text.startswith("EKF: sensor fault "):
                    words = text.split()
                    rec.sensor_named.append(f"{ts:.2f} {words[3]} {words[4].strip('():')}")
                elif comp == 1 and text.startswith("EKF: sensors disagree"):
                    rec.sensor_reports.append(f"{ts:.0f}s {text}")
                    if not any(f.clear_after_s is not None
                               and f.at_s <= ts <= f.at_s + f.clear_after_s + 5.0
                               for f in rec.faults):
                        rec.false_sensor_reports += 1
                elif "CRASH" in text:
                    rec.crash = text
                    rec.outcome = "crashed"
                    break
            elif t == "HEARTBEAT" and comp == PLANT_COMPID and \
                    m.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION:
                rec.outcome, rec.crash = "crashed", rec.crash or "plant in FLIGHT_TERMINATION"
                break
            elif t == "MISSION_ITEM_REACHED" and comp == 1 and m.seq >= last_seq:
                reached = True
            elif t == "EXTENDED_SYS_STATE" and comp == 1 and reached and \
                    m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                rec.outcome = "completed"
                break
        rec.sim_s = self.vt() - t0
        rec.wall_s = time.monotonic() - wall0
        rec.sensor_delays_s = sensor_delays(rec)
        if truth and rec.outcome == "completed":
            pos = np.array([geodetic_to_ned(la, lo, al, *HOME) for la, lo, al in truth])
            pe = path_error_m(pos, mission)
            rec.rms_path_error_m = float(np.sqrt(np.mean(pe ** 2)))
            rec.max_path_error_m = float(pe.max())

    # -- between missions -------------------------------------------------------------------
    def clear_faults(self, rec: MissionRecord) -> None:
        for name in dict.fromkeys(f.name for f in rec.faults):
            self.gs.faults.clear(name)

    def restart_simulation(self) -> None:
        """Restart the plant's simulation (t = 0, on the ground); the autopilot sees its time go
        back and rebuilds its estimator; wait until it is healthy and on the ground again."""
        self.gs.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1, component=PLANT_COMPID)
        self.restarts += 1
        back = self.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 1
                             and "plant time went back" in m.text, 20.0)
        if back is None:
            raise GcsError("the autopilot did not report the simulation's restart")
        self.wait_healthy()

    def wait_healthy(self) -> None:
        ok = self.wait_for(lambda m: m.get_type() == "SYS_STATUS" and m.get_srcComponent() == 1
                           and m.onboard_control_sensors_health & AHRS_HEALTHY, 20.0)
        if ok is None:
            raise GcsError("the autopilot's estimator did not become healthy")

    def land(self, timeout_sim_s: float = 150.0) -> bool:
        """NAV_LAND, wait for the touchdown (simulated time), disarm; False if that failed."""
        try:
            self.gs.action.land()
        except GcsError:
            pass  # on the ground already, or refused: judged by the landed state below
        t0 = self.vt()
        while self.vt() - t0 < timeout_sim_s:
            m = self.get()
            if m is not None and m.get_type() == "STATUSTEXT" and "CRASH" in m.text:
                return False
            if m is not None and m.get_type() == "EXTENDED_SYS_STATE" and \
                    m.get_srcComponent() == 1 and \
                    m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                try:
                    self.gs.action.disarm()
                except GcsError:
                    return False
                return True
        return False

    def recover(self, rec: MissionRecord) -> None:
        self.clear_faults(rec)
        steps = ["faults cleared"]
        if rec.outcome == "timed out":
            if self.land():
                steps.append("landed (NAV_LAND), disarmed")
            else:
                self.restart_simulation()
                steps.append("landing failed: simulation restarted")
        if rec.outcome == "crashed" or (self.args.between == "reboot"
                                        and "restarted" not in steps[-1]):
            self.restart_simulation()
            steps.append("simulation restarted")
        elif self.gs.telemetry.armed:  # completed: the vehicle disarms itself; make sure
            self.gs.action.disarm()
            steps.append("disarmed")
        rec.recovery = ", ".join(steps)

    def run(self, rng: np.random.Generator, records: list[MissionRecord]) -> None:
        while self.sim_total < self.args.sim_s:
            rec = plan_mission(rng, len(records) + 1, self.args.speeds)
            records.append(rec)
            try:
                self.fly(rec)
            except Hung as e:
                rec.outcome, rec.error = "hung", str(e)
                raise
            except GcsError as e:
                rec.outcome, rec.error = "error", str(e)
            self.log(f"mission {rec.index:3d} at {rec.speed_mps:g} m/s "
                     f"[{' '.join(f.label() for f in rec.faults) or 'no fault'}]: "
                     f"{rec.outcome} after {rec.sim_s:.0f} s"
                     + (f", rms {rec.rms_path_error_m:.2f} m" if rec.rms_path_error_m else "")
                     + (f" ({rec.crash or rec.error})" if rec.crash or rec.error else "")
                     + f"; simulated {self.sim_total:.0f}/{self.args.sim_s:g} s, "
                     f"wall {time.monotonic() - self.wall0:.0f} s")
            if rec.outcome == "error":
                self.clear_faults(rec)
                self.restart_simulation()
                rec.recovery = "faults cleared, simulation restarted"
            else:
                self.recover(rec)
        self._sample()


def memory_summary(rows: list[dict], key: str, skip_s: float = 600.0) -> dict:
    pts = [(r["sim_s"], r[key]) for r in rows if r.get(key) is not None]
    if not pts:
        return {}
    s = np.array([p[0] for p in pts])
    kb = np.array([p[1] for p in pts], dtype=float)
    late = s >= min(skip_s, s[-1] / 2)  # the warm-up (imports, first solves) left out
    slope = np.polyfit(s[late], kb[late], 1)[0] * 3600.0 if late.sum() >= 3 else float("nan")
    half = s >= s[-1] / 2  # a warm-up that takes longer than ten minutes shows up here
    slope2 = np.polyfit(s[half], kb[half], 1)[0] * 3600.0 if half.sum() >= 3 else float("nan")
    return {"start_mb": kb[0] / 1024, "end_mb": kb[-1] / 1024, "max_mb": kb.max() / 1024,
            "growth_mb_per_sim_h": slope / 1024, "last_half_growth_mb_per_sim_h": slope2 / 1024,
            "samples": len(pts)}


def exit_summaries(procs: dict) -> dict:
    out: dict = {}
    ap = [m for m in map(AP_SUMMARY.search, procs["autopilot"].lines) if m]
    if ap:
        out["autopilot_cycles"], out["autopilot_overruns"] = int(ap[-1][1]), int(ap[-1][2])
    si = [m for m in map(SITL_SUMMARY.search, procs["sitl"].lines) if m]
    if si:
        out["sitl_received"], out["sitl_dropped"] = int(si[-1][2]), int(si[-1][3])
        out["sitl_rejected"] = int(si[-1][4])
    out["autopilot_rc"] = procs["autopilot"].popen.returncode
    out["sitl_rc"] = procs["sitl"].popen.returncode
    return out


SENSOR_READING = {"su": "U", "sv": "V", "sn": "N", "se": "E"}  # fault name -> reading named


def sensor_delays(rec: MissionRecord) -> list[float | None]:
    """Per injected sensor fault of the mission (in order), the seconds from its onset to the
    autopilot naming its reading (the first "EKF: sensor fault" text for it between the onset
    and the clear), None if it was not named."""
    named = [(float(t), r) for t, r, _ in (x.split() for x in rec.sensor_named)]
    out: list[float | None] = []
    for f in rec.faults:
        if f.clear_after_s is None:
            continue
        hits = [t - f.at_s for t, r in named if r == SENSOR_READING.get(f.name)
                and f.at_s <= t <= f.at_s + f.clear_after_s]
        out.append(min(hits) if hits else None)
    return out


def table(records: list[MissionRecord], summary: dict) -> str:
    lines = [f"{'#':>3} {'m/s':>4} {'faults':<34} {'outcome':<10} {'sim s':>6} "
             f"{'rms m':>6}  reported"]
    for r in records:
        faults = " ".join(f.label() for f in r.faults) or "-"
        rms = f"{r.rms_path_error_m:6.2f}" if r.rms_path_error_m is not None else "     -"
        rep = [x.split(":")[0].split("s ", 1)[1] for x in r.fault_reports]
        if r.unexpected_fault_reports:
            rep.append(f"({r.unexpected_fault_reports} unexpected)")
        if r.sensor_reports:
            rep.append(f"sensor x{len(r.sensor_reports)}"
                       + (f" ({r.false_sensor_reports} false)" if r.false_sensor_reports else ""))
        for x in r.sensor_named:
            rep.append("named " + x.split(" ", 1)[1])
        lines.append(f"{r.index:3d} {r.speed_mps:4.1f} {faults:<34} {r.outcome:<10} "
                     f"{r.sim_s:6.0f} {rms}  {', '.join(rep) or '-'}"
                     + (f"  [{r.crash or r.error}]" if r.crash or r.error else ""))
    s = summary
    outcomes = ", ".join(f"{v} {k}" for k, v in s["outcomes"].items())
    lines += ["", f"missions {len(records)}: {outcomes}; simulation restarts {s['restarts']}; "
              f"FAULT reports {s['fault_reports']} ({s['unexpected_fault_reports']} naming no "
              f"injected model fault's parameter), sensor-fault reports {s['sensor_reports']} "
              f"({s['false_sensor_reports']} outside a sensor fault); sensor faults injected "
              f"{s['sensor_faults']}, their reading named {s['sensor_faults_named']} "
              f"({s['sensor_faults_named_1s']} within 1 s of the onset)",
              f"simulated {s['sim_s']:.0f} s ({s['flown_s']:.0f} s in missions) in "
              f"{s['wall_s']:.0f} wall s: real-time factor {s['rtf']:.2f}"]
    for k in ("sitl", "autopilot", "gcs"):
        m = s["memory"].get(k)
        if m:
            lines.append(f"RSS {k:<9} start {m['start_mb']:6.1f} MB  end {m['end_mb']:6.1f}  "
                         f"max {m['max_mb']:6.1f}  growth {m['growth_mb_per_sim_h']:+6.2f} MB "
                         f"per simulated hour ({m['last_half_growth_mb_per_sim_h']:+.2f} over "
                         f"the last half; {m['samples']} samples)")
    e = s["exit"]
    lines.append(f"autopilot: {e.get('autopilot_cycles', '?')} cycles, "
                 f"{e.get('autopilot_overruns', '?')} overruns (exit {e.get('autopilot_rc')}); "
                 f"plant: {e.get('sitl_received', '?')} messages received, "
                 f"{e.get('sitl_dropped', '?')} dropped, {e.get('sitl_rejected', '?')} "
                 f"commands rejected (exit {e.get('sitl_rc')})")
    if s.get("error"):
        lines.append(f"SOAK ENDED EARLY: {s['error']}")
    return "\n".join(lines)


def git_state() -> str:
    """'<commit>' or '<commit>+dirty' of the checkout this runs from ('' outside git)."""
    import subprocess

    repo = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "-uno"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("+dirty" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-s", type=float, default=3600.0, help="simulated seconds to fly")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 1.5, 2.0])
    ap.add_argument("--between", choices=("clear", "reboot"), default="clear",
                    help="between missions: clear the faults only (default), or also restart "
                         "the simulation (a fresh estimator)")
    ap.add_argument("--json", type=Path, help="write everything measured here")
    ap.add_argument("--workdir", type=Path)
    args = ap.parse_args(argv)

    def log(s: str) -> None:
        print(f"  soak: {s}", file=sys.stderr, flush=True)

    rng = np.random.default_rng(args.seed)
    commit = git_state()  # the code the processes load (others may edit the tree meanwhile)
    work = args.workdir or Path(tempfile.mkdtemp(prefix="heli-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    (work / "heli-sitl.parm").write_text(f"SIM_SEED {args.seed}\n")
    records: list[MissionRecord] = []
    error = ""
    wall0 = time.monotonic()
    soak = None
    with launch(work) as gs:
        procs = gs.processes
        log(f"plant pid {procs['sitl'].popen.pid}, autopilot pid {procs['autopilot'].popen.pid}"
            f", work dir {work}")
        with gs.subscribe(TYPES) as w:
            soak = Soak(gs, w, args, log)
            try:
                soak.run(rng, records)
            except (Hung, GcsError) as e:
                error = f"{type(e).__name__}: {e}"
                log(f"stopped: {error}")
    wall = time.monotonic() - wall0
    outcomes: dict[str, int] = {}
    for r in records:
        outcomes[r.outcome] = outcomes.get(r.outcome, 0) + 1
    summary = {
        "commit": commit, "seed": args.seed, "between": args.between, "speeds": args.speeds,
        "sim_s": soak.sim_total, "flown_s": sum(r.sim_s for r in records), "wall_s": wall,
        "rtf": soak.sim_total / wall, "outcomes": outcomes, "restarts": soak.restarts,
        "fault_reports": sum(len(r.fault_reports) for r in records),
        "unexpected_fault_reports": sum(r.unexpected_fault_reports for r in records),
        "sensor_reports": sum(len(r.sensor_reports) for r in records),
        "false_sensor_reports": sum(r.false_sensor_reports for r in records),
        "sensor_faults": sum(len(r.sensor_delays_s) for r in records),
        "sensor_faults_named": sum(d is not None for r in records for d in r.sensor_delays_s),
        "sensor_faults_named_1s": sum(d is not None and d <= 1.0 for r in records
                                      for d in r.sensor_delays_s),
        "memory": {k: memory_summary(soak.memory, k) for k in ("sitl", "autopilot", "gcs")},
        "exit": exit_summaries(procs), "error": error,
    }
    print(table(records, summary))
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": summary, "missions": [asdict(r) for r in
                                                                          records],
                                         "memory_samples": soak.memory}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
