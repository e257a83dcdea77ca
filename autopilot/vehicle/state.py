"""What the vehicle holds, declared once: the parts of :class:`autopilot.vehicle.Vehicle`
(links, plant, telemetry, commands, actions, loop) are mixins of one object, and each reads
and writes these. Assigned in :meth:`autopilot.vehicle.loop.Vehicle.__init__`."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, ClassVar

import numpy as np

if TYPE_CHECKING:
    from pymavlink.dialects.v20.ardupilotmega import MAVLink

    from autopilot.core import FlightCore
    from autopilot.fence_rally import FenceConfig
    from autopilot.guidance import Guidance, GuidanceStatus
    from autopilot.lib.mavlink.params import ParamProtocol
    from autopilot.lib.mavlink.signing import Signing
    from autopilot.lib.mavlink.udp import Address, MavUdp
    from autopilot.lib.params import ParamStore
    from autopilot.lib.rerun_log import FlightLog
    from autopilot.messages import Measurement, Setpoint, StateEstimate
    from autopilot.mission_protocol import MissionServer
    from autopilot.nav_check import NavHealth
    from autopilot.vehicle.commander import Commander, Decision
    from autopilot.vehicle.links import GcsLink
    from autopilot.vehicle.plant import CommandLatency
    from autopilot.vehicle.rt_trace import RtTrace
    from autopilot.vehicle.storage import BackgroundWriter


class VehicleState:
    # configuration
    store: ParamStore
    log: Callable[[str], None]
    rerun: FlightLog
    lockstep: bool
    sysid: int
    rate_hz: int
    dt_us: int  # the control period
    home: tuple[float, float, float]  # lat deg, lon deg, alt m (AMSL)
    # links
    plant_addr: Address
    _plant_peer: tuple[str, int]  # its resolved address: nothing else may speak there
    plant: MavUdp
    mav: MAVLink  # one sequence counter for everything we originate
    gcs: list[GcsLink]
    signing: Signing | None
    # the microservices and the pure cores
    params: ParamProtocol
    missions: MissionServer
    core: FlightCore
    guidance: Guidance
    commander: Commander
    _mission_loaded: bool  # guidance flies the uploaded mission (not a takeoff's own)
    # the plant link
    meas: Measurement | None  # the last state from the plant
    vel_ned: np.ndarray  # its NED velocity, m/s
    t_us: int | None  # simulation time of the last measurement
    last_plant_rx: float  # wall clock
    u: np.ndarray  # the command of the last cycle
    pending_target_us: int | None  # lockstep: the command waiting for its reply
    last_send_wall: float
    overruns: int
    overrun_events: int
    rejected_states: int
    foreign_plant_msgs: int
    cycles: int
    latency: CommandLatency  # real time: when commands take effect (FlightCore's lead_s)
    _writer: BackgroundWriter | None = None  # real time: files written off the loop
    rt: RtTrace | None  # real time: where the wall time between cycles goes (None: lockstep)
    core_cpu_s: float
    _applied: list[tuple[float, np.ndarray]]  # real time: the plant's echoes of held inputs
    _next_cycle_us: int | None  # real time: simulation time of the next cycle
    # the last cycle's outputs
    _status: GuidanceStatus | None
    _last_sp: Setpoint | None  # the last cycle's setpoint (the land detector's descent)
    _last_est: StateEstimate | None
    _nav: NavHealth | None  # the sensors' consistency
    _handover_reported: bool
    # telemetry
    MSG_IDS: ClassVar[dict[int, str]]  # message id -> stream name
    _stream_next: dict[str, int]  # stream -> simulation time it is next due, us
    _intervals: dict[str, int]  # SET_MESSAGE_INTERVAL overrides, us (-1 = off)
    _stream_ivs: list[tuple[str, int]] | None  # the streams on and their intervals, us (cache)
    _fence_config: FenceConfig | None  # the FENCE_ parameters as last read (vehicle.fence)
    _telemetry_due: int  # the earliest _stream_next of a stream that is on (0: look again)
    _next_hb: float  # wall clock of the next HEARTBEAT


    def _gcs_later(self, jobs: list[tuple[Callable[[], None], str]]) -> None: ...

    # the commander's state (autopilot.vehicle.commander), as the vehicle has always shown it
    @property
    def armed(self) -> bool:
        return self.commander.armed

    @armed.setter
    def armed(self, value: bool) -> None:
        self.commander.armed = value

    @property
    def mode(self) -> str:
        return self.commander.mode

    @mode.setter
    def mode(self, value: str) -> None:
        self.commander.mode = value

    @property
    def landed(self) -> bool:
        return self.commander.landed

    @landed.setter
    def landed(self, value: bool) -> None:
        self.commander.landed = value

    @property
    def landed_state(self) -> int:
        return int(self.commander.landed_state)

    @property
    def plant_lost(self) -> bool:
        return self.commander.plant_lost

    if TYPE_CHECKING:  # provided by the parts, used across them
        def statustext(self, text: str, severity: int = ...) -> None: ...
        def tell(self, decision: Decision) -> None: ...
        def to_gcs(self, msg) -> None: ...
        def to_gcs_raw(self, buf: bytes) -> None: ...
        def _now_s(self) -> float: ...
        def prearm(self) -> str: ...
        def arm(self, on: bool, force: bool = False) -> tuple[bool, str]: ...
        def set_mode(self, name: str) -> tuple[bool, str]: ...
        def takeoff(self, alt_m: float) -> tuple[bool, str]: ...
        def _load_mission(self) -> tuple[bool, str]: ...
        def start_mission(self) -> tuple[bool, str]: ...
        def _in_air_restart(self) -> None: ...
        def _home_from_fix(self, lat: float, lon: float, alt: float, restart: bool) -> None: ...
        def _plant_command_ack(self, msg) -> bool: ...
        def _build_core(self) -> None: ...
        def _cycle(self) -> None: ...
        def _send_controls(self, target_us: int) -> None: ...
        def _send_stream(self, stream: str) -> None: ...
        def _set_interval(self, msg_id: int, interval_us: float) -> tuple[bool, str]: ...
        def _rates_changed(self) -> None: ...
        def autopilot_version(self): ...
        def home_position_msg(self): ...
        @property
        def home_learnt(self) -> bool: ...
        def gps_global_origin_msg(self): ...
        def _inject_failure(self, p: list[float], msg, link: GcsLink, addr: Address
                            ) -> tuple[int | None, str]: ...
        def _do_set_home(self, p: list[float], p5: float, p6: float, p7: float,
                         is_int: bool) -> tuple[int, str]: ...
