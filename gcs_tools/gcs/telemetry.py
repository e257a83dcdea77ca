"""``gs.telemetry``: what the vehicle reports, read from the link's cache (MAVSDK's Telemetry).

The I/O thread keeps the last message of each type per (sysid, compid), the STATUSTEXTs, the
NAMED_VALUE_FLOATs and the vehicle's clock; this namespace reads them: armed, flight mode,
the vehicle's time, the autopilot's estimates, the one-line status. It also records: a .tlog
of everything received (pymavlink's format: 8-byte big-endian microseconds, then the packet).
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.geodesy import e7_to_deg
from autopilot.lib.mavlink import modes
from autopilot.lib.params import fmt_value

if TYPE_CHECKING:
    from gcs_tools.gcs.core import GroundStation


class Recording:
    """A .tlog being written (see :meth:`Telemetry.record`); a context manager."""

    def __init__(self, gs: GroundStation, path: Path, file: Any) -> None:
        self.gs, self.path, self._file = gs, path, file
        self.count = 0
        # the I/O thread may be inside write() while stop() runs: one lock, so the file is
        # never written after it is closed (a message arriving then is simply not recorded)
        self._lock = threading.Lock()

    def write(self, msg) -> None:
        """One message (called by the I/O thread)."""
        usec = int(time.time() * 1e6) & ~3  # the tlog stamp is wall time (pymavlink's)
        with self._lock:
            if self._file.closed:
                return
            self._file.write(struct.pack(">Q", usec) + msg.get_msgbuf())
            self.count += 1

    def stop(self) -> None:
        if self.gs._stop_recording(self):
            with self._lock:
                self._file.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class Telemetry:
    """The vehicle's state as last reported (``gs.telemetry``)."""

    def __init__(self, gs: GroundStation) -> None:
        self._gs = gs

    @property
    def flight_mode(self) -> str:
        """The vehicle's name of the last HEARTBEAT's mode ('AUTO.MISSION', 'GUIDED'), '?'
        before one (autopilot.lib.mavlink.modes.decode)."""
        hb = self._gs.last("HEARTBEAT")
        return "?" if hb is None else modes.decode(hb.custom_mode, hb.autopilot)

    @property
    def armed(self) -> bool:
        hb = self._gs.last("HEARTBEAT")
        return bool(hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def vehicle_time_s(self) -> float | None:
        """The vehicle's clock (s) as last reported (SYSTEM_TIME, ATTITUDE, ...), or None."""
        clock = self._gs.vehicle_clock
        return None if clock is None else clock[0]

    def estimates_text(self) -> str:
        """The autopilot's NAMED_VALUE_FLOAT values (parameter estimates), 'NAME=v ...'."""
        gs = self._gs
        named = {name: v for (comp, name), v in gs.named_values.items()
                 if comp == gs.target_component}
        return " ".join(f"{k}={fmt_value(round(v, 4))}" for k, v in sorted(named.items()))

    def status_line(self) -> str:
        """mode, armed, position, battery, mission seq, the autopilot's estimates."""
        last = self._gs.last
        hb = last("HEARTBEAT")
        if hb is None:
            return "no vehicle heartbeat"
        parts = [f"{self.flight_mode:<13}", "ARMED   " if self.armed else "disarmed"]
        gp = last("GLOBAL_POSITION_INT")
        if gp is not None:
            parts.append(f"lat {e7_to_deg(gp.lat):.7f} lon {e7_to_deg(gp.lon):.7f} "
                         f"alt {gp.relative_alt * 1e-3:6.1f} m")
        else:
            parts.append("pos n/a")
        ss = last("SYS_STATUS")
        if ss is not None and ss.battery_remaining >= 0:
            parts.append(f"batt {ss.battery_remaining}%")
        else:
            parts.append("batt n/a")
        mc = last("MISSION_CURRENT")
        total = getattr(mc, "total", 0) if mc is not None else 0
        seq_text = "n/a" if mc is None else (f"{mc.seq}/{total}" if total not in (0, 65535)
                                             else f"{mc.seq}")
        parts.append(f"wp {seq_text}")
        est_text = self.estimates_text()
        parts.append(f"est {est_text}" if est_text else "est n/a")
        vt = self.vehicle_time_s()
        if vt is not None:
            parts.append(f"t {vt:7.1f} s")
        return "  ".join(parts)

    def record(self, path: str | Path) -> Recording:
        """Write every message received from now on to a .tlog (pymavlink's format, as
        mavutil's setup_logfile writes it) until the Recording is stopped or closed."""
        path = Path(path)
        f = open(path, "wb")  # closed by Recording.stop
        rec = Recording(self._gs, path, f)
        try:
            self._gs._start_recording(rec)
        except BaseException:
            f.close()
            raise
        return rec
