"""The flight view: both processes log to one Rerun recording (rerun-sdk 0.46).

Modes (``--rerun MODE`` of heli-sitl and heli-autopilot; ``--rerun-id ID`` is the shared
recording id, a UUID the launcher picks so that the plant's and the autopilot's data land in one
recording):

- ``spawn``: start a viewer (or reuse the one on port 9876) and stream to it;
- ``connect`` / ``connect=URL``: stream to a running viewer (default
  ``rerun+http://127.0.0.1:9876/proxy``);
- ``save=FILE.rrd``: write a file (each process its own; ``gcs_tools.procs.launch`` merges the
  two parts into one file after the flight with ``rerun rrd merge``);
- ``off``: nothing (rerun is not even imported).

Default: ``spawn`` when there is a display ($DISPLAY or $WAYLAND_DISPLAY), otherwise a file beside
the process's working state (``<params>.rrd``).

Timeline ``sim_time`` (simulation seconds). World frame: NED metres from home, logged as is, with
``ViewCoordinates.FRD`` on ``/world`` (x north, y east, z down) so that the viewer shows up as up.
Velocities in model units (ft/s, rad/s). Entity paths: gcs_tools/README.md (Flight view).

Cost: scalars are buffered and sent with ``send_columns`` every ``FLUSH_S`` of simulation time
(one call per series, not one per sample): every cycle, except the +-2 sigma bounds and the
plant's true parameters (10 Hz); 3-D poses at ``POSE_HZ`` (to a viewer at once, so it moves
smoothly; to a file batched with the scalars), the trails re-sent at each flush, thinned to
``TRAIL_STRIDE``. Every call
into rerun is guarded: an exception is counted (``failures``) and reported now and then, never
raised, so a slow or dead viewer cannot stop a flight (the SDK itself buffers and drops).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import uuid
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.lib.frames import quaternion_xyzw
from autopilot.lib.model import ESTIMABLE, INPUT_NAMES, VEL, YAW_RATE

APP_ID = "heli-ftampc"
TIMELINE = "sim_time"
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
POSE_HZ = 10.0  # 3-D vehicle pose
TRAIL_POINTS = 600  # recent positions kept (at POSE_HZ: a minute)
TRAIL_STRIDE = 2  # every second one of them drawn (0.2 s apart: a smooth curve at these speeds)
FLUSH_S = 1.0  # scalar batches to a viewer, simulation seconds (live plots lag by this)
FLUSH_SAVE_S = 5.0  # to a file: nobody watches, fewer and bigger chunks cost less
TRUTH_PARAM_HZ = 10.0  # /estimates/*_truth from the plant
SIGMA_HZ = 10.0  # /estimates/*_hi, *_lo (the estimates themselves every cycle)
PARAM_NAMES = ESTIMABLE
INPUTS = INPUT_NAMES
AXES = ("u", "v", "w", "r")
WIND_AXES = ("north", "east", "down")  # /wind/<axis>: the filter's wind, NED m/s
WIND_HZ = 10.0  # /wind/* (estimate, +-2 sigma) and /wind/*_truth
# fuselage about 3.6 m long; rotor 3.07 m across
BODY_HALF_SIZE = (1.8, 0.3, 0.45)
AXIS_LEN_M = 1.5
TRUTH_COLOR = (60, 180, 75)  # the plant's vehicle and trail
ESTIMATE_COLOR = (245, 130, 48)  # the autopilot's
MIN_FRAME_M = 10.0  # the 3-D view frames at least this half-size around the mission
EYE_DISTANCE = 3.2  # eye distance from the frame's middle, in frame half-sizes


@dataclass(frozen=True)
class RerunMode:
    kind: str  # off, spawn, connect, save
    target: str | None = None  # connect: URL; save: file

    def __str__(self) -> str:
        return self.kind if self.target is None else f"{self.kind}={self.target}"


def parse_mode(text: str) -> RerunMode:
    """'spawn' | 'connect' | 'connect=URL' | 'save=FILE.rrd' | 'off' -> RerunMode."""
    kind, eq, target = text.strip().partition("=")
    kind = kind.lower()
    if kind in ("off", "spawn") and not eq:
        return RerunMode(kind)
    if kind == "connect":
        return RerunMode("connect", target or DEFAULT_URL)
    if kind == "save" and target:
        return RerunMode("save", target)
    raise ValueError(f"--rerun {text!r}: expected spawn, connect[=URL], save=FILE.rrd or off")


def _mode_arg(text: str) -> RerunMode:
    try:
        return parse_mode(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def default_mode(state_file: Path) -> RerunMode:
    """spawn with a display, else save=<state_file>.rrd (beside the process's working state)."""
    if has_display():
        return RerunMode("spawn")
    return RerunMode("save", str(Path(state_file).with_suffix(".rrd")))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--rerun", type=_mode_arg, default=None, metavar="MODE",
                    help="flight view in Rerun: spawn (a viewer), connect[=URL] (a running "
                         "viewer), save=FILE.rrd or off; default spawn with a display, "
                         "otherwise save beside the parameter file (<params>.rrd)")
    ap.add_argument("--rerun-id", default=None, metavar="ID",
                    help="Rerun recording id shared with the other process (default: a new "
                         "UUID, i.e. a recording of its own)")


def part_path(path: str | Path, role: str) -> Path:
    """Where one process writes when the launcher asked for one file: FILE -> FILE.<role>.rrd."""
    p = Path(path)
    return p.with_name(f"{p.stem}.{role}.rrd")


def merge_rrd(parts: Sequence[Path], out: Path, timeout_s: float = 60.0) -> bool:
    """Merge .rrd files (same recording id: one recording; blueprints kept) with the rerun CLI."""
    import subprocess

    parts = [p for p in parts if Path(p).exists()]
    if not parts:
        return False
    try:
        r = subprocess.run([sys.executable, "-m", "rerun", "rrd", "merge", *map(str, parts),
                            "-o", str(out)], capture_output=True, timeout=timeout_s,
                           stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError):
        return False
    return r.returncode == 0 and Path(out).exists()


def mission_eye(points_ned_m) -> dict[str, list[float]]:
    """Where the 3-D view's eye goes to frame these points (NED m: home, the waypoints, the
    flight's extent): above and to the south-west of their middle, far enough back that the
    box around them fills about two thirds of the view, looking at the middle, up is up. The
    keywords of ``rerun.blueprint.EyeControls3D`` (``position``, ``look_target``,
    ``eye_up``), in /world's coordinates (FRD)."""
    pts = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid = (lo + hi) / 2.0
    extent = max(MIN_FRAME_M, float(np.max(hi - lo)) / 2.0)
    back = EYE_DISTANCE * extent
    eye = mid + back * np.array([-0.62, -0.62, -0.48])  # south-west, above (z is down)
    return {"position": [float(v) for v in eye], "look_target": [float(v) for v in mid],
            "eye_up": [0.0, 0.0, -1.0]}


def blueprint(eye: dict[str, list[float]] | None = None):
    """The default layout: the 3-D world and the events on the left, time series on the right.

    The plots span the whole flight (not the viewer's default window around the time cursor);
    the 3-D view's eye frames the mission when ``eye`` is given (:func:`mission_eye`), else the
    viewer frames what it has."""
    import rerun.blueprint as rrb

    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                  end=rrb.TimeRangeBoundary.infinite()))

    def series(name: str, *paths: str) -> Any:
        return rrb.TimeSeriesView(name=name, origin="/", contents=list(paths), axis_x=whole)

    velocities = rrb.Grid(*(series(a, f"/timeseries/{a}", f"/timeseries/{a}_sp",
                                   f"/timeseries/{a}_truth") for a in AXES),
                          grid_columns=2, name="velocities")
    estimates = rrb.Grid(*(series(n, f"/estimates/{n}", f"/estimates/{n}_hi",
                                  f"/estimates/{n}_lo", f"/estimates/{n}_truth")
                           for n in PARAM_NAMES), grid_columns=3, name="estimates")
    wind = rrb.Grid(*(series(a, f"/wind/{a}", f"/wind/{a}_hi", f"/wind/{a}_lo",
                             f"/wind/{a}_truth") for a in WIND_AXES),
                    grid_columns=3, name="wind")
    inputs = series("inputs", "/inputs/**", "/plant/inputs/**")
    health = rrb.Horizontal(series("EKF NIS", "/ekf/**"), series("MPC", "/mpc/**"),
                            name="EKF / MPC")
    world = rrb.Spatial3DView(name="world (NED, up is up)", origin="/world",
                              eye_controls=None if eye is None else rrb.EyeControls3D(
                                  position=eye["position"], look_target=eye["look_target"],
                                  eye_up=eye["eye_up"]))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, rrb.TextLogView(name="events", origin="/events"),
                         row_shares=[3, 1]),
            rrb.Tabs(velocities, estimates, wind, inputs, health, name="time series"),
            column_shares=[1, 1],
        ),
        collapse_panels=True,
    )


class _Series:
    """Scalar series sharing one time column, buffered and sent with send_columns."""

    def __init__(self, paths: Sequence[str]) -> None:
        self.paths = tuple(paths)
        self.t: list[float] = []
        self.rows: list[np.ndarray] = []

    def add(self, t_s: float, row) -> None:
        self.t.append(t_s)
        self.rows.append(row)

    def flush(self, rec, rr) -> None:
        if not self.t:
            return
        t, rows = self.t, self.rows
        self.t, self.rows = [], []
        data = np.asarray(rows, dtype=float).reshape(len(t), len(self.paths))
        index = [rr.TimeColumn(TIMELINE, duration=np.asarray(t))]
        for j, path in enumerate(self.paths):
            rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=data[:, j]))


_LEVELS = {0: "CRITICAL", 1: "CRITICAL", 2: "CRITICAL", 3: "ERROR", 4: "WARN", 5: "INFO",
           6: "INFO", 7: "DEBUG"}


class FlightLog:
    """The thin logger both processes use. Disabled (mode off, or rerun failed to start): every
    method returns at once."""

    def __init__(self, mode: RerunMode | None = None, recording_id: str | None = None,
                 role: str = "process", log: Callable[[str], None] | None = None) -> None:
        self.mode = mode or RerunMode("off")
        self.role = role
        self.recording_id = recording_id or str(uuid.uuid4())
        # one layout per recording: a process sharing the autopilot's recording (the plant
        # launched beside it) leaves the layout to the autopilot, whose later one (framing the
        # mission) would otherwise compete with it in the merged file
        self.sends_layout = role == "autopilot" or recording_id is None
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.failures = 0
        self.sink_lost = False  # close() could not flush: the viewer is gone or hung
        # the autopilot's events at /events, the plant's below it
        self.events_path = "/events" if role == "autopilot" else "/events/plant"
        self.enabled = False
        self.t_s = 0.0
        self._rr: Any = None
        self.rec: Any = None
        self._series: dict[str, _Series] = {}
        self._next_flush = -math.inf
        self._next_pose: dict[str, float] = {}
        self._trails: dict[str, deque] = {}
        self._trail_sent: dict[str, float] = {}
        self._trail_color: dict[str, tuple[int, int, int]] = {}
        self._poses: dict[str, tuple[list, list, list]] = {}  # file mode: t, pos, quat batches
        self._static_done: set[str] = set()
        self._last_truth_t = math.nan
        self._mode: tuple[str, bool] | None = None
        self._faults_active: list[str] = []
        self._paths: dict[tuple[str, ...], list[str]] = {}
        if self.mode.kind != "off":
            self._open()

    # -- setup -----------------------------------------------------------------------------
    def _open(self) -> None:
        try:
            import rerun as rr

            self._rr = rr
            self.rec = rr.RecordingStream(APP_ID, recording_id=self.recording_id)
            kind, target = self.mode.kind, self.mode.target
            if kind == "spawn":
                try:
                    self.rec.spawn(connect=True)
                except Exception as e:  # no viewer binary, no display ...
                    fallback = Path(f"heli-{self.role}.rrd").resolve()
                    self.log(f"heli-{self.role}: rerun: cannot spawn a viewer ({e}); saving "
                             f"to {fallback}")
                    self.mode = RerunMode("save", str(fallback))
                    self.rec.save(fallback)
            elif kind == "connect":
                self.rec.connect_grpc(target)
            else:
                if target is None:  # parse_mode and default_mode always name the file
                    raise ValueError("save needs a file (save=FILE.rrd)")
                Path(target).parent.mkdir(parents=True, exist_ok=True)
                self.rec.save(target)
            if self.sends_layout:
                self.rec.send_blueprint(blueprint(), make_active=True, make_default=True)
            self.rec.log("/world", rr.ViewCoordinates.FRD, static=True)
            self.enabled = True
            self.log(f"heli-{self.role}: rerun {self.mode}, recording {self.recording_id}")
        except Exception as e:
            self.enabled = False
            self.log(f"heli-{self.role}: rerun disabled: {e}")

    def _fail(self, e: BaseException) -> None:
        self.failures += 1
        n = self.failures
        if n in (1, 10, 100, 1000) or n % 10000 == 0:
            self.log(f"heli-{self.role}: rerun logging failed ({n} so far): {e}")

    def _at(self, t_s: float) -> None:
        self.rec.set_time(TIMELINE, duration=t_s)

    def _add(self, group: str, paths: Sequence[str], t_s: float, row) -> None:
        s = self._series.get(group)
        if s is None or s.paths != tuple(paths):
            if s is not None:
                s.flush(self.rec, self._rr)
            s = self._series[group] = _Series(paths)
        s.add(t_s, row)

    def _maybe_flush(self, t_s: float) -> None:
        if t_s >= self._next_flush or t_s < self._next_flush - 2 * FLUSH_SAVE_S:
            self._next_flush = t_s + (FLUSH_SAVE_S if self.mode.kind == "save" else FLUSH_S)
            self.flush_series()

    def flush_series(self) -> None:
        rr, rec = self._rr, self.rec
        for s in self._series.values():
            s.flush(rec, rr)
        for who, (ts, pos, quat) in self._poses.items():
            if ts:
                rec.send_columns(f"/world/{who}/vehicle",
                                 indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(ts))],
                                 columns=rr.Transform3D.columns(translation=np.asarray(pos),
                                                                quaternion=np.asarray(quat)))
                ts.clear()
                pos.clear()
                quat.clear()
        for who, trail in self._trails.items():
            if len(trail) > 1 and trail[-1][0] != self._trail_sent.get(who):
                t_last, last = trail[-1]
                self._trail_sent[who] = t_last
                pts = [p for _, p in list(trail)[::-1][::TRAIL_STRIDE]][::-1]
                if pts[-1] is not last:
                    pts.append(last)
                self._at(t_last)
                rec.log(f"/world/{who}/path", rr.LineStrips3D(
                    [pts], colors=[self._trail_color[who]], radii=[0.05]))

    def _static(self, key: str, fn: Callable[[], None]) -> None:
        if key not in self._static_done:
            self._static_done.add(key)
            fn()

    def _due(self, table: dict[str, float], key: str, t_s: float, hz: float) -> bool:
        nxt = table.get(key, -math.inf)
        if t_s >= nxt or t_s < nxt - 2.0 / hz:  # due, or the clock went back (a restart)
            table[key] = t_s + 1.0 / hz - 1e-9
            return True
        return False

    # -- shared pieces ---------------------------------------------------------------------
    def _vehicle(self, who: str, t_s: float, pos_ned_m, euler_rad, color) -> None:
        """/world/<who>/vehicle (pose at POSE_HZ) and /world/<who>/path (recent trail)."""
        rr, rec = self._rr, self.rec
        ent = f"/world/{who}/vehicle"

        def geometry() -> None:
            rec.log(ent, rr.Boxes3D(half_sizes=[BODY_HALF_SIZE], colors=[color],
                                    fill_mode="solid", labels=[who]), static=True)
            rec.log(f"{ent}/axes", rr.Arrows3D(
                vectors=np.eye(3) * AXIS_LEN_M,
                colors=[(230, 40, 40), (40, 200, 40), (40, 80, 230)],
                labels=["x fwd", "y right", "z down"]), static=True)

        self._static(ent, geometry)
        self._trail_color[who] = color
        if not self._due(self._next_pose, who, t_s, POSE_HZ):
            return
        pos = [float(v) for v in pos_ned_m]
        trail = self._trails.setdefault(who, deque(maxlen=TRAIL_POINTS))
        if trail and t_s < trail[-1][0]:
            trail.clear()
        trail.append((t_s, pos))
        quat = quaternion_xyzw(*(float(a) for a in euler_rad))
        if self.mode.kind == "save":
            ts, ps, qs = self._poses.setdefault(who, ([], [], []))
            ts.append(t_s)
            ps.append(pos)
            qs.append(quat)
            return
        self._at(t_s)
        rec.log(ent, rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=quat)))

    def _series_style(self) -> None:
        rr, rec = self._rr, self.rec
        for a in AXES:
            for suffix, color, width in (("", (31, 119, 180), 1.5), ("_sp", (255, 127, 14), 1.5),
                                         ("_truth", (44, 160, 44), 1.0)):
                rec.log(f"/timeseries/{a}{suffix}", rr.SeriesLines(
                    names=[f"{a}{suffix}"], colors=[color], widths=[width]), static=True)
        # an estimate with its 2-sigma band and the truth: the parameters, and the wind
        band = (("", (31, 119, 180), 2.0), ("_hi", (160, 190, 230), 1.0),
                ("_lo", (160, 190, 230), 1.0), ("_truth", (44, 160, 44), 2.0))
        for path, label in ([(f"/estimates/{n}", n) for n in PARAM_NAMES]
                            + [(f"/wind/{a}", f"wind {a}") for a in WIND_AXES]):
            for suffix, color, width in band:
                rec.log(f"{path}{suffix}", rr.SeriesLines(
                    names=[f"{label}{suffix or ' estimate'}"], colors=[color], widths=[width]),
                    static=True)

    def event(self, text: str, severity: int = 6, t_s: float | None = None,
              path: str | None = None) -> None:
        """A TextLog at the moment it happens (MAVLink severity -> level)."""
        if not self.enabled:
            return
        try:
            self._at(self.t_s if t_s is None else t_s)
            level = _LEVELS.get(int(severity), "INFO")
            self.rec.log(path or self.events_path, self._rr.TextLog(text, level=level))
        except Exception as e:
            self._fail(e)

    # -- the plant -------------------------------------------------------------------------
    def truth(self, truth) -> None:
        """One plant step: /world/truth/*, /plant/inputs/*, /timeseries/*_truth,
        /estimates/*_truth, /wind/*_truth (the plant's wind, NED m/s, steady plus gusts), and
        fault onsets and ends as events."""
        if not self.enabled:
            return
        try:
            t = truth.t_us * 1e-6
            if t == self._last_truth_t:  # the same state sent again (a retry, idle resend)
                return
            self._last_truth_t = self.t_s = t
            x = truth.x
            self._static("truth-style", self._series_style)
            self._vehicle("truth", t, truth.pos_ned_m, truth.euler_rad, TRUTH_COLOR)
            row = np.concatenate([x[VEL], x[YAW_RATE], truth.u_applied])
            self._add("plant", [f"/timeseries/{a}_truth" for a in AXES]
                      + [f"/plant/inputs/{n}" for n in INPUTS], t, row)
            if self._due(self._next_pose, "params", t, TRUTH_PARAM_HZ):
                p = truth.params
                self._add("truth-params", [f"/estimates/{n}_truth" for n in PARAM_NAMES], t,
                          [float(getattr(p, n)) for n in PARAM_NAMES])
            wind = getattr(truth, "wind_ned_mps", None)
            if wind is not None and self._due(self._next_pose, "wind-truth", t, WIND_HZ):
                self._add("truth-wind", [f"/wind/{a}_truth" for a in WIND_AXES], t, wind)
            self._maybe_flush(t)
        except Exception as e:
            self._fail(e)

    def faults(self, t_us: int, schedule) -> None:
        """The plant's faults in force (a sitl.faults.FaultSchedule): an event at the moment
        the set changes (an onset, or a fault cleared)."""
        if not self.enabled or not (schedule.model or schedule.actuator or schedule.sensor
                                    or self._faults_active):
            return
        active = schedule.active(t_us)
        if active == self._faults_active:
            return
        t_s = t_us * 1e-6
        old, self._faults_active = self._faults_active, list(active)
        for f in active:
            if f not in old:
                self.event(f"fault onset: {f}", 4, t_s)
        for f in old:
            if f not in active:
                self.event(f"fault ended: {f}", 5, t_s)

    # -- the autopilot ---------------------------------------------------------------------
    def flight_mode(self, name: str, armed: bool) -> None:
        """An event when the flight mode or the arming state changes (however it changed)."""
        if not self.enabled or (name, armed) == self._mode:
            return
        self._mode = (name, armed)
        self.event(f"mode {name}, {'armed' if armed else 'disarmed'}", 6)

    def home(self, lat: float, lon: float, alt: float) -> None:
        if not self.enabled:
            return
        try:
            self.rec.log("/world/home", self._rr.Points3D(
                [[0.0, 0.0, 0.0]], radii=[0.3], colors=[(255, 255, 255)],
                labels=[f"home {lat:.6f}, {lon:.6f}, {alt:.1f} m"]), static=True)
        except Exception as e:
            self._fail(e)

    def mission(self, mission) -> None:
        """/world/mission: the waypoints (Points3D) and the path flown (LineStrips3D)."""
        if not self.enabled:
            return
        try:
            rr = self._rr
            wps = [list(w.pos_ned_m) for w in mission.waypoints]
            path = mission.path_ned_m()
            # static: the mission in force is drawn over the whole timeline (a recording opens
            # at its start, before the upload), and a new one replaces it, as a ground
            # station's map shows the vehicle's current mission
            self.rec.log("/world/mission",
                         rr.Points3D(wps, radii=[0.25], colors=[(255, 200, 0)],
                                     labels=[f"{w.seq} {w.kind}" for w in mission.waypoints]),
                         rr.LineStrips3D([path], colors=[(255, 200, 0)], radii=[0.04]),
                         static=True)
            self.frame([[0.0, 0.0, 0.0], *wps, *path])
        except Exception as e:
            self._fail(e)

    def frame(self, points_ned_m) -> None:
        """Send the layout again with the 3-D eye framing these points (a mission arrived)."""
        if not self.enabled or not self.sends_layout:
            return
        try:
            self.rec.send_blueprint(blueprint(mission_eye(points_ned_m)), make_active=True,
                                    make_default=True)
        except Exception as e:
            self._fail(e)

    # -- a replay (gcs_tools.view): the same entities from another source ------------------
    def pose(self, who: str, t_s: float, pos_ned_m, euler_rad,
             color: tuple[int, int, int] = ESTIMATE_COLOR) -> None:
        """/world/<who>/vehicle and its trail, as a live flight logs them."""
        if not self.enabled:
            return
        try:
            self.t_s = t_s
            self._static("autopilot-style", self._series_style)
            self._vehicle(who, t_s, pos_ned_m, euler_rad, color)
            self._maybe_flush(t_s)
        except Exception as e:
            self._fail(e)

    def scalars(self, group: str, paths: Sequence[str], t_s: float, row) -> None:
        """One row of scalar series (``paths``, one value each) at t_s."""
        if not self.enabled:
            return
        try:
            self._add(group, paths, t_s, row)
            self._maybe_flush(t_s)
        except Exception as e:
            self._fail(e)

    def cycle(self, meas, sp, out) -> None:
        """One autopilot cycle: pose, velocities and setpoints, inputs, estimates with +-2
        sigma, the wind estimate with +-2 sigma (when the filter has one), NIS, MPC solve time
        and iterations."""
        if not self.enabled:
            return
        try:
            t = float(meas.t_s)
            self.t_s = t
            est = out.estimate
            self._static("autopilot-style", self._series_style)
            self._vehicle("estimate", t, meas.pos_ned_m, meas.euler_rad, ESTIMATE_COLOR)
            names = est.theta_names
            th = est.theta
            mpc = out.mpc
            row = np.concatenate([
                est.x[VEL], est.x[YAW_RATE], sp.vector, out.command.u, th,
                [est.nis, mpc.solve_time_s * 1e3 if mpc else math.nan,
                 mpc.iterations if mpc else math.nan]])
            paths = self._paths.get(names)
            if paths is None:
                paths = self._paths[names] = (
                    [f"/timeseries/{a}" for a in AXES] + [f"/timeseries/{a}_sp" for a in AXES]
                    + [f"/inputs/{n}" for n in INPUTS] + [f"/estimates/{n}" for n in names]
                    + ["/ekf/nis", "/mpc/solve_ms", "/mpc/iterations"])
                self._paths[("sigma", *names)] = (
                    [f"/estimates/{n}_hi" for n in names] + [f"/estimates/{n}_lo" for n in names])
            self._add("cycle", paths, t, row)
            if self._due(self._next_pose, "sigma", t, SIGMA_HZ):  # the bounds move slowly
                sd = est.theta_std
                self._add("sigma", self._paths[("sigma", *names)], t,
                          np.concatenate([th + 2 * sd, th - 2 * sd]))
            wind = getattr(est, "wind_ned_mps", None)
            if wind is not None and self._due(self._next_pose, "wind", t, WIND_HZ):
                wsd = est.wind_std_mps
                self._add("wind", [f"/wind/{a}{s}" for s in ("", "_hi", "_lo")
                                   for a in WIND_AXES], t,
                          np.concatenate([wind, wind + 2 * wsd, wind - 2 * wsd]))
            self._maybe_flush(t)
        except Exception as e:
            self._fail(e)

    # -- end -------------------------------------------------------------------------------
    def close(self, timeout_s: float = 2.0) -> None:
        """Send what is buffered and flush the sink (at most timeout_s)."""
        if not self.enabled:
            return
        self.enabled = False
        try:
            self.flush_series()
            self.rec.flush(timeout_sec=timeout_s)
        except Exception as e:
            self._fail(e)
            self.sink_lost = True
            try:  # a dead viewer: do not wait for it again at exit
                self._rr.unregister_shutdown()
            except Exception:
                pass

    def finish(self, code: int) -> int:
        """The process's exit, after close(): when the viewer was unreachable, rerun-sdk 0.46
        still waits up to 5 s per sink for a final connection while the stream is dropped at
        interpreter exit; nothing is left to send, so leave at once (stdio flushed first)."""
        if not self.sink_lost:
            return code
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def open_log(mode: RerunMode | None, recording_id: str | None, state_file: Path, role: str,
             log: Callable[[str], None] | None = None) -> FlightLog:
    """The process's logger: the mode given, or the default for this machine (default_mode)."""
    return FlightLog(mode or default_mode(state_file), recording_id, role, log)
