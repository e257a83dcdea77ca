"""A lockstep MAVLink client of the plant: what the autopilot does on its plant link, in a small
class, for scripted flights, tests and benchmarks. A real pymavlink connection over UDP.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.frames import euler_from_quaternion
from autopilot.lib.geodesy import e7_to_deg, geodetic_to_ned
from autopilot.lib.mavlink.plant_link import LOCKSTEP_FLAG, PLANT_COMPID, PLANT_SYSID


def sim_state_geodetic(m) -> tuple[float, float, float]:
    """SIM_STATE's true position (degrees, degrees, m AMSL): its lat_int / lon_int (1e-7
    degrees, about a centimetre) where the sender fills them, else its float fields, which the
    MAVLink spec deprecates for them: a float32 of -82 degrees has a step of 7.6e-6 degrees,
    0.75 m of east (at 28 degrees of latitude), and a path error taken from it was about 0.2 m
    rms of that alone."""
    lat_i, lon_i = getattr(m, "lat_int", 0), getattr(m, "lon_int", 0)
    if lat_i or lon_i:
        return e7_to_deg(lat_i), e7_to_deg(lon_i), float(m.alt)
    return float(m.lat), float(m.lon), float(m.alt)


@dataclass(frozen=True)
class NavState:
    """A decoded HIL_STATE_QUATERNION (SI)."""

    t_us: int
    euler_rad: np.ndarray
    rates_radps: np.ndarray
    vel_ned_mps: np.ndarray
    lat_deg: float
    lon_deg: float
    alt_m: float

    @staticmethod
    def from_msg(m) -> NavState:
        return NavState(
            t_us=int(m.time_usec), euler_rad=euler_from_quaternion(m.attitude_quaternion),
            rates_radps=np.array([m.rollspeed, m.pitchspeed, m.yawspeed]),
            vel_ned_mps=np.array([m.vx, m.vy, m.vz]) / 100.0,
            lat_deg=e7_to_deg(m.lat), lon_deg=e7_to_deg(m.lon), alt_m=m.alt * 1e-3,
        )

    def pos_ned(self, home: tuple[float, float, float]) -> np.ndarray:
        return geodetic_to_ned(self.lat_deg, self.lon_deg, self.alt_m, *home)


class PlantLink:
    """Talk to a plant at 127.0.0.1:port as its (lockstep) peer."""

    def __init__(self, port: int, host: str = "127.0.0.1", source_system: int = 1,
                 source_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
                 timeout_s: float = 10.0) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{port}",
                                               source_system=source_system,
                                               source_component=source_component,
                                               dialect="ardupilotmega")
        self.timeout_s = timeout_s
        self.last: NavState | None = None
        self.truth = None
        self.statustexts: list[str] = []

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> PlantLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _recv(self, types: set[str], timeout_s: float | None = None):
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {sorted(types)} from the plant")
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.5))
            if m is None:
                continue
            t = m.get_type()
            if t == "SIM_STATE":
                self.truth = m
            elif t == "STATUSTEXT":
                self.statustexts.append(m.text)
            if t in types:
                return m

    def hello(self) -> NavState:
        """Announce ourselves (HEARTBEAT) and wait for the plant's state."""
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_HELICOPTER,
                                     mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        self.last = NavState.from_msg(self._recv({"HIL_STATE_QUATERNION"}))
        return self.last

    def send_controls(self, u, armed: bool, time_usec: int, lockstep: bool = True) -> None:
        controls = [float(v) for v in u] + [0.0] * (16 - len(u))
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        self.conn.mav.hil_actuator_controls_send(time_usec, controls, mode,
                                                 LOCKSTEP_FLAG if lockstep else 0)

    def step(self, u, dt_us: int, armed: bool = True) -> NavState:
        """Hold inputs u for dt_us of simulation time; return the state at the end."""
        assert self.last is not None, "call hello() first"
        target = self.last.t_us + dt_us
        self.send_controls(u, armed, target)
        refused = len([t for t in self.statustexts if "refused" in t])
        while True:
            m = self._recv({"HIL_STATE_QUATERNION"})
            if m.time_usec >= target or m.time_usec < self.last.t_us:  # answered, or restarted
                self.last = NavState.from_msg(m)
                return self.last
            # Not yet at the target: the plant's idle re-send of its state (once a second
            # while nothing arrives) crossed our request, or the request was refused. The
            # plant treats a repeated target as a retry, so asking again is safe.
            if len([t for t in self.statustexts if "refused" in t]) > refused:
                raise ValueError(f"the plant refused the step to t={target} us: "
                                 f"{self.statustexts[-1]}")
            self.send_controls(u, armed, target)

    def wait_statustext(self, substring: str, timeout_s: float | None = None) -> str:
        """The first STATUSTEXT (already seen or arriving) containing substring."""
        while True:
            for t in self.statustexts:
                if substring in t:
                    return t
            self._recv({"STATUSTEXT"}, timeout_s)

    # -- parameters (addressed to the plant component) -----------------------------------
    def param_set(self, name: str, value: float) -> float:
        """PARAM_SET and wait for the PARAM_VALUE answer; returns the value the plant holds."""
        self.conn.mav.param_set_send(PLANT_SYSID, PLANT_COMPID, name.encode(), float(value),
                                     mavlink.MAV_PARAM_TYPE_REAL32)
        while True:
            m = self._recv({"PARAM_VALUE", "PARAM_ERROR"})
            if m.param_id == name:
                if m.get_type() == "PARAM_ERROR":
                    raise KeyError(f"{name}: error {m.error}")
                return m.param_value

    def param_get(self, name: str) -> float:
        self.conn.mav.param_request_read_send(PLANT_SYSID, PLANT_COMPID, name.encode(), -1)
        while True:
            m = self._recv({"PARAM_VALUE", "PARAM_ERROR"})
            if m.param_id == name:
                if m.get_type() == "PARAM_ERROR":
                    raise KeyError(f"{name}: error {m.error}")
                return m.param_value
