"""Guidance flown against an ideal point-mass vehicle.

The vehicle follows the velocity setpoint exactly: the body setpoint (ft/s) is rotated back into
NED with the current attitude (eq. 44, level here) and integrated, the heading integrates r, the
ground stops it (landed when on the ground and not climbing). Given a mission, When guidance flies
it in simulation time (50 Hz), Then the sequence, path error, speed limits, heading and events are
as specified.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from autopilot import scurve
from autopilot.guidance import Guidance, GuidanceConfig, sqrt_controller
from autopilot.lib.frames import body_to_ned, wrap_pi
from autopilot.lib.geodesy import ned_to_geodetic
from autopilot.lib.units import FT_TO_M, M_TO_FT
from autopilot.mission import (
    CMD_LAND,
    CMD_RTL,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_RELATIVE_ALT,
    Mission,
    MissionItem,
    path_error_m,
)
from gcs_tools.mission_files import DEFAULT_HOME, double_circle

DT = 0.02
LAT, LON, ALT = DEFAULT_HOME


@dataclass
class Log:
    t: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    vel: list = field(default_factory=list)
    psi: list = field(default_factory=list)
    phase: list = field(default_factory=list)
    reached: list = field(default_factory=list)
    status: list = field(default_factory=list)

    def arrays(self):
        return np.array(self.t), np.array(self.pos), np.array(self.vel), np.array(self.psi)


class PointMass:
    """Follows the body velocity setpoint exactly; level attitude; heading from r."""

    def __init__(self, pos=(0.0, 0.0, 0.0), psi=0.0):
        self.pos = np.array(pos, dtype=float)
        self.psi = float(psi)
        self.landed = self.pos[2] >= 0.0
        self.t = 0.0

    def step(self, g: Guidance, log: Log | None = None):
        euler = np.array([0.0, 0.0, self.psi])
        sp, st = g.update(self.t, self.pos.copy(), np.zeros(3), euler, self.landed)
        v_body = np.array([sp.u_fps, sp.v_fps, sp.w_fps]) * FT_TO_M
        v = body_to_ned(*euler) @ v_body
        self.pos = self.pos + v * DT
        self.psi += sp.r_radps * DT
        self.t = round(self.t + DT, 9)
        if self.pos[2] >= 0.0:
            self.pos[2] = 0.0
            self.landed = v[2] >= 0.0
        else:
            self.landed = False
        if log is not None:
            log.t.append(self.t)
            log.pos.append(self.pos.copy())
            log.vel.append(v)
            log.psi.append(self.psi)
            log.phase.append(st.phase)
            log.reached += st.reached
            log.status.append(st)
        return sp, st

    def fly(self, g: Guidance, t_max: float, until=None, log: Log | None = None):
        while self.t < t_max:
            _, st = self.step(g, log)
            if until is not None and until(st):
                return st
        return None


def circle_mission(**kw) -> Mission:
    return Mission.from_items(double_circle(*DEFAULT_HOME, **kw), *DEFAULT_HOME)


def items_from_ned(points, land=True):
    """Home, takeoff to the first point's height, waypoints (north, east, alt), land."""
    def geo(n, e):
        lat, lon, _ = ned_to_geodetic((n, e, 0.0), LAT, LON, ALT)
        return round(lat * 1e7), round(lon * 1e7)
    hx, hy = geo(0.0, 0.0)
    items = [MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=hx, y=hy, z=ALT),
             MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, param4=math.nan, z=points[0][2])]
    for p in points:
        extra = p[3] if len(p) > 3 else {}
        x, y = geo(p[0], p[1])
        items.append(MissionItem(len(items), FRAME_RELATIVE_ALT, CMD_WAYPOINT, x=x, y=y, z=p[2],
                                 param4=extra.get("yaw", math.nan),
                                 param1=extra.get("hold", 0.0)))
    if land:
        items.append(MissionItem(len(items), FRAME_RELATIVE_ALT, CMD_LAND, param4=math.nan))
    return items


def started(mission, psi=0.0, config=None):
    g = Guidance(mission, config)
    veh = PointMass(psi=psi)
    veh.step(g)  # guidance learns it is on the ground
    ok, why = g.start()
    assert ok, why
    return g, veh


# -- the double circle --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def double_circle_flight():
    m = circle_mission()
    g, veh = started(m, psi=0.3)
    log = Log()
    end = veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log)
    return m, g, log, end


def test_double_circle_is_flown_in_order_and_completes(double_circle_flight):
    m, g, log, end = double_circle_flight
    assert end is not None and end.mission_state == "complete" and g.mission_state == "complete"
    assert log.reached == [w.seq for w in m.waypoints]  # 1, 3, 4, ..., 50, 51 (land)
    phases = [p for i, p in enumerate(log.phase) if i == 0 or p != log.phase[i - 1]]
    assert phases == ["takeoff", "waypoint", "land", "done"]
    t, pos, _, _ = log.arrays()
    assert np.allclose(pos[-1], 0.0, atol=0.1)  # landed at home
    # 2 * 62.8 m at 2 m/s plus takeoff and landing: about 95 s
    assert 85.0 < t[-1] < 105.0


def test_double_circle_stays_on_the_path_at_cruise_speed(double_circle_flight):
    m, _, log, _ = double_circle_flight
    t, pos, vel, _ = log.arrays()
    err = path_error_m(pos, m)
    assert err.max() < 1.0  # measured 0.40 m (at the top, where the climb turns into descent)
    on_circle = np.array([p == "waypoint" for p in log.phase])
    vh = np.hypot(vel[:, 0], vel[:, 1])
    # flown smoothly: once up to speed (a 0.5 m/s^2 ramp from the takeoff, its ends
    # jerk-limited) it never slows
    settle = on_circle & (t > t[on_circle][0] + 6.0)
    last = np.nonzero(on_circle)[0][-1]
    settle[last - 250:] = False  # the last 5 s: slowing to stop above the landing point
    assert vh[settle].min() > 1.95
    # the radius of the flown circle
    r = np.hypot(pos[settle, 0] - 10.0, pos[settle, 1])
    assert np.all(np.abs(r - 10.0) < 1.0)


def test_double_circle_respects_the_speed_limits(double_circle_flight):
    _, _, log, _ = double_circle_flight
    _, pos, vel, _ = log.arrays()
    cfg = GuidanceConfig()
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= 2.0 + 1e-9  # DO_CHANGE_SPEED 2 m/s
    assert -vel[:, 2].max() >= -cfg.descent_speed_mps - 1e-9
    assert -vel[:, 2].min() <= cfg.climb_speed_mps + 1e-9
    landing = np.array([p == "land" for p in log.phase])
    low = landing & (-pos[:, 2] < 1.5)  # (the change of speed at 2 m is jerk-limited)
    high = landing & (-pos[:, 2] > 2.1)
    assert vel[low, 2].max() == pytest.approx(0.3, abs=0.01)  # slower near the ground
    assert vel[high, 2].max() == pytest.approx(0.5)


def test_double_circle_keeps_the_initial_heading(double_circle_flight):
    _, _, log, _ = double_circle_flight
    _, _, _, psi = log.arrays()
    assert np.allclose(psi, 0.3, atol=1e-9)  # body velocities at constant heading


def test_slower_cruise_from_do_change_speed():
    g, veh = started(circle_mission(speed_mps=1.0))
    log = Log()
    veh.fly(g, 60.0, log=log)
    _, _, vel, _ = log.arrays()
    assert np.hypot(vel[:, 0], vel[:, 1]).max() == pytest.approx(1.0)
    assert g.set_speed(1.5) and g.cruise_mps == 1.5
    assert not g.set_speed(-1.0) and not g.set_speed(100.0)


# -- body frame, heading law --------------------------------------------------------------------

def test_body_frame_conversion_heading_east_going_north_is_negative_v():
    # Given a vehicle facing east (psi = 90 deg) asked to go north (loiter target 5 m north)
    g = Guidance(None, GuidanceConfig(cmd_accel_mps2=0.0))  # the command at once, unramped
    g.update(0.0, [0.0, 0.0, -10.0], np.zeros(3), [0.0, 0.0, math.pi / 2], False)
    g.hold([5.0, 0.0, -10.0])
    sp, st = g.update(0.02, [0.0, 0.0, -10.0], np.zeros(3), [0.0, 0.0, math.pi / 2], False)
    # Then north is to its left: v < 0, u = w = 0 (eq. 43: v_b = T_i^b v_ned)
    assert st.vel_cmd_ned_mps[0] > 0.5
    assert sp.u_fps == pytest.approx(0.0, abs=1e-9) and sp.w_fps == pytest.approx(0.0, abs=1e-9)
    assert sp.v_fps == pytest.approx(-st.vel_cmd_ned_mps[0] * M_TO_FT)
    # and with a tilted attitude the full rotation is used
    euler = np.array([0.1, -0.2, 2.5])
    sp, st = g.update(0.04, [0.0, 0.0, -10.0], np.zeros(3), euler, False)
    expect = body_to_ned(*euler).T @ st.vel_cmd_ned_mps * M_TO_FT
    assert np.allclose(sp.vector[:3], expect)
    assert np.allclose(body_to_ned(*euler) @ (sp.vector[:3] * FT_TO_M), st.vel_cmd_ned_mps)


def test_yaw_rate_is_a_saturated_wrapped_proportional_law():
    cfg = GuidanceConfig(yaw_gain=1.0, yaw_rate_max_radps=0.5)
    items = items_from_ned([(0.0, 0.0, 10.0, {"yaw": -170.0})])
    g = Guidance(Mission.from_items(items, *DEFAULT_HOME), cfg)
    g.update(0.0, [0, 0, -10.0], np.zeros(3), [0, 0, math.radians(170.0)], False)
    assert g.start()[0]
    # from 170 deg to -170 deg the short way is +20 deg: r = +0.349, not -5.9 saturated
    sp, st = g.update(0.02, [0, 0, -10.0], np.zeros(3), [0, 0, math.radians(170.0)], False)
    sp, st = g.update(0.04, [0, 0, -10.0], np.zeros(3), [0, 0, math.radians(170.0)], False)
    assert st.yaw_target_rad == pytest.approx(math.radians(-170.0))
    assert sp.r_radps == pytest.approx(math.radians(20.0))
    sp, _ = g.update(0.06, [0, 0, -10.0], np.zeros(3), [0, 0, math.radians(-100.0)], False)
    assert sp.r_radps == pytest.approx(-0.5)  # -70 deg: saturated
    assert wrap_pi(math.radians(350.0)) == pytest.approx(math.radians(-10.0))


def test_item_yaw_is_flown_to():
    items = items_from_ned([(10.0, 0.0, 5.0, {"yaw": 90.0}), (10.0, 10.0, 5.0)])
    g, veh = started(Mission.from_items(items, *DEFAULT_HOME))
    log = Log()
    veh.fly(g, 120.0, until=lambda s: s.phase == "done", log=log)
    assert abs(wrap_pi(veh.psi - math.pi / 2)) < 1e-3


# -- stops, holds, corners -----------------------------------------------------------------------

def test_sharp_corner_and_final_waypoint_slow_down_and_hold_time_is_kept():
    items = items_from_ned([(0.0, 0.0, 5.0), (20.0, 0.0, 5.0), (20.0, 20.0, 5.0, {"hold": 3.0}),
                            (0.0, 20.0, 5.0)])
    m = Mission.from_items(items, *DEFAULT_HOME)
    g, veh = started(m)
    log = Log()
    veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log)
    t, pos, vel, _ = log.arrays()
    assert log.reached == [1, 2, 3, 4, 5, 6]
    vh = np.hypot(vel[:, 0], vel[:, 1])
    near = lambda n, e: np.hypot(pos[:, 0] - n, pos[:, 1] - e) < 1.0  # noqa: E731
    assert vh[near(20.0, 0.0)].min() < 0.6  # the 90 deg corner: a stop
    assert vh.max() == pytest.approx(2.0)
    hold = np.array([p == "hold" for p in log.phase])
    assert hold.sum() * DT == pytest.approx(3.0, abs=0.05)
    assert np.all(np.hypot(pos[hold, 0] - 20.0, pos[hold, 1] - 20.0) < 1.0)
    assert path_error_m(pos, m).max() < 1.0


class UncachedGuidance(Guidance):
    """The reference: the look-ahead speed computed afresh every cycle (no per-leg cache)."""

    def _pass_speed(self, i, origin):
        return scurve.pass_speed(self._mission(), i, self._current_target() - origin,
                                 self.cruise_mps, self.config)


def test_the_per_leg_pass_speed_is_the_one_computed_every_cycle():
    # Given a mission with a stop, a partial corner, a hold and a speed change half-way
    items = items_from_ned([(0.0, 0.0, 5.0), (20.0, 0.0, 5.0), (30.0, 8.0, 5.0),
                            (30.0, 20.0, 5.0, {"hold": 1.0}), (0.0, 20.0, 5.0)])
    m = Mission.from_items(items, *DEFAULT_HOME)
    (g, veh), (g_ref, veh_ref) = started(m), started(m, config=None)
    g_ref.__class__ = UncachedGuidance
    # When both fly it (the speed limit and then the config changed in flight, as DO_CHANGE_SPEED
    # and a WPNAV_ parameter do)
    for k in range(6000):
        if k == 1500:
            assert g.set_speed(1.2) and g_ref.set_speed(1.2)
        if k == 3000:
            g.config = g_ref.config = GuidanceConfig(accel_mps2=0.3)
        sp, st = veh.step(g)
        sp_ref, st_ref = veh_ref.step(g_ref)
        # Then the setpoints are identical, cycle by cycle
        assert (sp.u_fps, sp.v_fps, sp.w_fps, sp.r_radps) == (
            sp_ref.u_fps, sp_ref.v_fps, sp_ref.w_fps, sp_ref.r_radps), k
        assert st.phase == st_ref.phase
        if st.phase == "done":
            break
    assert st.phase == "done"


def test_set_current_jumps_ahead():
    m = circle_mission()
    g, veh = started(m)
    log = Log()
    veh.fly(g, 30.0, until=lambda s: 3 in s.reached, log=log)
    assert g.set_current(40)
    assert g.current_seq == 40
    veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log)
    assert log.reached == [1, 3] + list(range(40, 52))
    assert not g.set_current(99)
    # a DO_ item: it runs, the next navigation item becomes current
    g2 = Guidance(circle_mission(speed_mps=1.2), GuidanceConfig(cruise_speed_mps=3.0))
    veh2 = PointMass(pos=(0.0, 0.0, -10.0))
    veh2.step(g2)
    assert g2.set_current(2) and g2.current_seq == 3
    assert g2.start()[0]
    veh2.step(g2)
    assert g2.cruise_mps == 1.2


def test_start_needs_a_takeoff_on_the_ground_and_a_mission():
    assert Guidance(None).start() == (False, "no mission")
    g = Guidance(circle_mission())
    PointMass().step(g)
    assert g.set_current(10)
    ok, why = g.start()
    assert not ok and "not a takeoff" in why
    sp, st = g.update(0.0, np.zeros(3), np.zeros(3), np.zeros(3), True)
    assert np.allclose(sp.vector, 0.0) and st.phase == "idle" and st.mission_state == "idle"


# -- RTL and hold --------------------------------------------------------------------------------

def test_rtl_climbs_returns_and_lands_at_home():
    items = items_from_ned([(0.0, 0.0, 4.0), (30.0, 20.0, 4.0), (30.0, 40.0, 4.0)])
    g, veh = started(Mission.from_items(items, *DEFAULT_HOME))
    veh.fly(g, 100.0, until=lambda s: 3 in s.reached)
    assert g.rtl()
    log = Log()
    end = veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log)
    assert end is not None and end.mission_state == "paused"
    phases = [p for i, p in enumerate(log.phase) if i == 0 or p != log.phase[i - 1]]
    assert phases == ["rtl_climb", "rtl_return", "land", "done"]
    _, pos, vel, _ = log.arrays()
    assert (-pos[:, 2]).max() == pytest.approx(10.0, abs=0.25)  # climbed to RTL_ALT first
    ret = np.array([p == "rtl_return" for p in log.phase])
    assert np.all(np.abs(pos[ret, 2] + 10.0) < 0.25)  # returned at that height
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= 2.0 + 1e-9
    assert np.hypot(*pos[-1, :2]) < 1.0 and pos[-1, 2] == 0.0
    assert not g.rtl()  # on the ground: ignored


def test_rtl_item_in_a_mission_completes_it():
    items = items_from_ned([(0.0, 0.0, 12.0), (15.0, 0.0, 12.0)], land=False)
    items.append(MissionItem(len(items), FRAME_RELATIVE_ALT, CMD_RTL))
    g, veh = started(Mission.from_items(items, *DEFAULT_HOME))
    log = Log()
    end = veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log)
    assert end.mission_state == "complete" and log.reached == [1, 2, 3, 4]
    _, pos, _, _ = log.arrays()
    assert (-pos[:, 2]).max() == pytest.approx(12.0, abs=0.25)  # above RTL_ALT: no extra climb
    assert np.hypot(*pos[-1, :2]) < 1.0


def test_hold_keeps_position_then_start_resumes():
    m = circle_mission()
    g, veh = started(m)
    veh.fly(g, 60.0, until=lambda s: 10 in s.reached)
    g.hold()
    log = Log()
    veh.fly(g, veh.t + 10.0, log=log)
    _, pos, _, _ = log.arrays()
    assert set(log.phase) == {"loiter"} and log.status[-1].mission_state == "paused"
    # it brakes at the command's rate limits (2 m/s at 1 m/s^2: 2 m, and the jerk limit's
    # 4 m/s^3 takes 0.25 s to reach that deceleration: 0.25 m more) and comes back
    v, a, j = g.cruise_mps, g.config.cmd_accel_mps2, g.config.cmd_jerk_mps3
    brake = v**2 / (2 * a) + v * a / (2 * j)
    assert np.linalg.norm(pos - pos[0], axis=1).max() < brake + 0.2
    assert np.linalg.norm(pos[-1] - pos[0]) < 0.1  # held where it was
    assert g.start()[0]
    log2 = Log()
    end = veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log2)
    assert end.mission_state == "complete"
    assert log2.reached == list(range(11, 52))
    assert path_error_m(np.array(log2.pos), m).max() < 1.0


def test_land_command_lands_where_it_is():
    g, veh = started(circle_mission())
    veh.fly(g, 60.0, until=lambda s: 8 in s.reached)
    here = veh.pos.copy()
    assert g.land()
    log = Log()
    veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log)
    assert np.hypot(*(veh.pos[:2] - here[:2])) < 1.0 and veh.landed


def test_airborne_without_a_job_loiters_and_status_fields():
    g = Guidance(None)
    veh = PointMass(pos=(3.0, 4.0, -7.0))
    _, st = veh.step(g)
    assert st.phase == "loiter" and st.seq == 0 and st.reached == ()
    assert np.allclose(st.target_ned_m, [3.0, 4.0, -7.0]) and st.wp_dist_m == pytest.approx(0.0)


def test_sqrt_controller_is_continuous():
    k, a = 1.0, 0.5
    lin = a / k**2
    assert sqrt_controller(lin - 1e-9, k, a) == pytest.approx(sqrt_controller(lin + 1e-9, k, a))
    assert sqrt_controller(-2.0, k, a) == -sqrt_controller(2.0, k, a)


# -- jerk-limited navigation (autopilot.scurve) ---------------------------------------------------

def test_the_jerk_shaper_keeps_its_limits_on_a_step_and_settles_without_overshoot():
    sh, dt, accel, jerk = scurve.JerkShaper(), 0.02, 1.0, 4.0
    out = np.array([sh.step(k * dt, [0.0, 0.0, 0.0] if k < 5 else [0.5, -0.3, 0.1], accel, jerk)
                    for k in range(400)])
    a = np.diff(out, axis=0) / dt
    assert np.linalg.norm(a, axis=1).max() <= accel + 1e-9
    assert np.linalg.norm(np.diff(a, axis=0), axis=1).max() / dt <= jerk * (1 + 1e-9)
    target = np.array([0.5, -0.3, 0.1])
    along = out @ target / (target @ target)  # the step's fraction done
    assert along.max() <= 1.0 + 1e-6 and np.linalg.norm(out[-1] - target) < 1e-6
    # a target within the limits is passed through unchanged (its change fed forward)
    sh = scurve.JerkShaper()
    ts = np.arange(300) * dt
    smooth = np.stack([0.5 * (1.0 - np.cos(ts)), 0.2 * (1.0 - np.cos(0.5 * ts)), 0 * ts], axis=1)
    got = np.array([sh.step(t, v, accel, jerk) for t, v in zip(ts, smooth, strict=True)])
    np.testing.assert_allclose(got, smooth, atol=1e-12)


def test_the_jerk_shaper_leaves_a_free_horizontal_to_its_acceleration_limit_alone():
    """free_xy: the horizontal follows its target with the change limited to accel only (a
    position hold's correction), the vertical still jerk-limited, and neither in the other's
    limits; back to shaped, the horizontal goes on from where it was, without a step."""
    rng = np.random.default_rng(7)
    sh, dt, accel, jerk = scurve.JerkShaper(), 0.02, 1.0, 2.0
    noise = 0.004 * rng.standard_normal((200, 2))  # mm/s of correction, changing each cycle
    out = []
    for k in range(200):
        tgt = [noise[k, 0], noise[k, 1], -1.0 if k >= 10 else 0.0]  # a climb starts at 0.2 s
        out.append(sh.step(k * dt, tgt, accel, jerk, free_xy=True))
    got = np.array(out)
    np.testing.assert_allclose(got[1:, :2], noise[1:], atol=1e-12)  # passed through
    az = np.diff(got[:, 2]) / dt
    assert np.abs(np.diff(az)).max() / dt <= jerk * (1 + 1e-9)  # the vertical jerk-limited
    assert got[-1, 2] == pytest.approx(-1.0, abs=1e-3)
    # the same target shaped whole: the horizontal noise is filtered (what near hover took
    # the u excitation away from the parameter estimate)
    sh2 = scurve.JerkShaper()
    shaped = np.array([sh2.step(k * dt, [noise[k, 0], noise[k, 1], 0.0], accel, jerk)
                       for k in range(200)])
    assert np.std(np.diff(shaped[:, 0])) < 0.5 * np.std(np.diff(noise[:, 0]))
    # a step beyond the acceleration limit is slewed at it
    before = sh.v[:2].copy()
    sh.step(4.0, [1.0, 0.0, -1.0], accel, jerk, free_xy=True)
    assert np.linalg.norm(sh.v[:2] - before) == pytest.approx(accel * dt)
    # shaped again: continuous, then within the limits
    nxt = [sh.step(4.0 + k * dt, [1.0, 0.0, -1.0], accel, jerk) for k in range(1, 4)]
    assert abs(nxt[0][0] - sh.v[0]) <= 3 * accel * dt


def test_the_takeoff_climbs_hold_is_the_position_laws_correction_unshaped():
    """In the vertical climb the horizontal command is the hold's correction of the
    navigation position's noise (pos_gain times the error), not a jerk-filtered version of it;
    on the legs after it the command is jerk-limited again (the double circle's test)."""
    rng = np.random.default_rng(3)
    g, veh = started(circle_mission(speed_mps=2.0))
    cfg = g.config
    errs, cmds = [], []
    for _ in range(150):
        noisy = veh.pos + np.array([*(0.003 * rng.standard_normal(2)), 0.0])
        sp, st = g.update(veh.t, noisy, np.zeros(3), np.array([0.0, 0.0, veh.psi]), veh.landed)
        assert st.phase == "takeoff"
        errs.append((st.target_ned_m - noisy)[:2])
        cmds.append(st.vel_cmd_ned_mps[:2])
        veh.pos = veh.pos + st.vel_cmd_ned_mps * DT
        veh.landed = False
        veh.t = round(veh.t + DT, 9)
    want = cfg.pos_gain * np.array(errs)
    # (within 1 %: the climb's shaped vertical, a hair over the climb limit as it levels off,
    # scales the whole vector back to it)
    np.testing.assert_allclose(np.array(cmds)[5:], want[5:], rtol=0.01, atol=1e-9)
    # jerk-limited, the same correction came out filtered: its changes per cycle a fraction
    # of the law's
    sh = scurve.JerkShaper()
    shaped = np.array([sh.step(k * DT, [*w, 0.0], cfg.cmd_accel_mps2, cfg.cmd_jerk_mps3)
                       for k, w in enumerate(want)])
    assert np.std(np.diff(shaped[5:, 0])) < 0.5 * np.std(np.diff(np.array(cmds)[5:, 0]))


def test_a_blended_corner_is_the_arc_tangent_to_both_legs():
    a, b = np.array([0.0, 0.0, -5.0]), np.array([10.0, 0.0, -5.0])
    c = b + 10.0 * np.array([math.cos(math.radians(40.0)), math.sin(math.radians(40.0)), 0.0])
    bl = scurve.corner_blend(a, b, c, 2.0)
    assert bl is not None and bl.d_m == 2.0
    assert bl.radius_m == pytest.approx(2.0 / math.tan(math.radians(20.0)))
    # it starts on the incoming leg, d before the corner, along it; ends on the outgoing one
    q, tan = scurve.blend_reference(bl, b - [2.0, 0.0, 0.0])
    np.testing.assert_allclose(q, b - [2.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tan, bl.t_in, atol=1e-9)
    end = b + 2.0 * bl.t_out
    q, tan = scurve.blend_reference(bl, end - 1e-7 * bl.t_out)
    np.testing.assert_allclose(q, end, atol=1e-6)
    np.testing.assert_allclose(tan, bl.t_out, atol=1e-6)
    assert scurve.blend_reference(bl, b - [5.0, 0.0, 0.0]) is None  # on the straight part
    # half of the shorter leg at most; nothing to blend in line or for a zero-length leg
    assert scurve.corner_blend(a, b, b + 0.4 * bl.t_out, 2.0).d_m == pytest.approx(0.2)
    assert scurve.corner_blend(a, b, 2 * b - a, 2.0) is None
    assert scurve.corner_blend(a, b, b, 2.0) is None


def test_the_double_circle_command_turns_within_the_acceleration_and_jerk_limits(
        double_circle_flight):
    """The command on the circle: the 15 degree kinks blended and the rest jerk-limited, its
    acceleration within cmd_accel_mps2 and its jerk within cmd_jerk_mps3 once on the circle
    (the steps of 2 v sin(7.5 deg) at every waypoint are gone)."""
    _, g, log, _ = double_circle_flight
    t = np.array(log.t)
    v = np.array([s.vel_cmd_ned_mps for s in log.status])
    on = np.array([p == "waypoint" for p in log.phase])
    cruise = on & (t > t[on][0] + 6.0)
    cruise[np.nonzero(on)[0][-1] - 250:] = False
    a = np.diff(v, axis=0) / DT
    assert np.linalg.norm(a[cruise[1:]], axis=1).max() <= g.config.cmd_accel_mps2 + 1e-9
    jerk = np.linalg.norm(np.diff(a, axis=0), axis=1) / DT
    # (10 %: the speed limits scale the shaped command; 2.10 measured)
    assert jerk[cruise[2:]].max() <= g.config.cmd_jerk_mps3 * 1.1
    # and on the circle the acceleration is the turn's, about v^2 / r (2 m/s on 10 m)
    assert np.median(np.linalg.norm(a[cruise[1:], :2], axis=1)) == pytest.approx(0.4, rel=0.1)


# -- in flight: the commands guidance leads to ------------------------------------------------

def _command_steps(rec) -> np.ndarray:
    """rms change per 20 ms cycle of each command (fractions of the [-1, 1] travel), airborne."""
    u = np.array([out.command.u for _, truth, out in rec if -truth.pos_ned_m[2] > 0.5])
    return np.sqrt(np.mean(np.diff(u, axis=0) ** 2, axis=0))


@pytest.mark.timeout(600)
def test_nominal_flight_commands_do_not_chatter():
    """Issue 13: guidance steers by the sensor check's filtered position and ramps its velocity
    command, so the position noise and the double circle's corners no longer step the commands.
    Flown with the MPC's move weights at 200 (MPC_R_*; at the default 20 the MPC's answer to
    the velocity noise alone moves d_lat and d_lon about 0.015 per cycle), every command moves
    at most 0.01 of its travel per cycle (rms; the raw position made it 0.04), and the path
    error is no worse than it was (rms 0.09 m, max 0.24 m)."""
    from gcs_tools import scenario

    scn = scenario.load("nominal")
    scn.core = {**scn.core, "r_weights": (200.0,) * 4}
    rec: list = []
    m = scenario.run_inproc(scn, record=rec)
    assert m["passed"], m["failures"]
    steps = _command_steps(rec)
    assert np.all(steps <= 0.011), steps
    assert m["rms_path_error_m"] <= 0.09 and m["max_path_error_m"] <= 0.24, m
    assert m["sensor_fault_first_s"] is None  # no false sensor report


@pytest.mark.timeout(600)
def test_nominal_flight_in_wind_has_no_false_sensor_report_and_smoother_commands():
    """In 3 m/s of wind with 0.5 m/s turbulence, at the default move weights: the sensor check
    stays quiet (the wind moves the helicopter, not one reading against another) and guidance
    contributes no chatter of its own (the raw position made the commands move 0.04 per cycle,
    0.02 at most remains)."""
    from gcs_tools import scenario

    scn = scenario.load("nominal")
    scn.wind = {"speed_mps": 3.0, "from_deg": 270.0, "turb_mps": 0.5}
    rec: list = []
    m = scenario.run_inproc(scn, record=rec)
    assert m["completed"] and not m["crashed"]
    assert m["sensor_fault_first_s"] is None and m["sensor_fault"] is None
    steps = _command_steps(rec)
    assert np.all(steps <= 0.03), steps


def _follow_reference(g: Guidance, pos, a, b, v_end, v_start):
    """Guidance._follow as it was, in numpy (the reference its plain-float form is pinned to):
    (command, passed, cross-track, along-track speed)."""
    cfg = g.config
    seg = b - a
    length = float(np.linalg.norm(seg))
    t_hat = seg / length
    s = float((pos - a) @ t_hat)
    e = a + min(max(s, 0.0), length) * t_hat - pos
    remaining = length - s
    th = math.hypot(t_hat[0], t_hat[1])
    vz_lim = g.climb_mps if t_hat[2] < 0.0 else g.descent_mps
    v_path = min(g.cruise_mps / th if th > 1e-9 else math.inf,
                 vz_lim / abs(t_hat[2]) if abs(t_hat[2]) > 1e-9 else math.inf)
    if v_end <= 0.0:
        acc = cfg.accel_mps2 if th >= abs(t_hat[2]) else cfg.accel_z_mps2
        v_at = min(v_path, sqrt_controller(remaining, cfg.pos_gain, acc))
    else:
        v_at = min(v_path, math.sqrt(v_end**2 + 2.0 * cfg.accel_mps2 * max(remaining, 0.0)))
    v0 = max(v_start, cfg.stop_speed_mps)
    v_at = min(v_at, math.sqrt(v0 * v0 + 2.0 * cfg.accel_mps2 * max(s, 0.0)))
    corr = max(abs(v_at), cfg.min_xtrack_speed_mps) / cfg.lookahead_m * e
    nc = float(np.linalg.norm(corr))
    if nc > g.cruise_mps:
        corr *= g.cruise_mps / nc
    return v_at * t_hat + corr, s >= length, float(np.linalg.norm(e)), v_at


def test_the_plain_float_path_following_is_the_numpy_one():
    """Guidance._follow (the leg's geometry in plain floats) against its numpy form, over
    random legs (level, climbing, vertical), positions before, along, beside and past them,
    and stops or pass speeds: the same command, progress, cross-track error and speed to
    1e-12 m/s (the same expressions; numpy's dot sums in its own order)."""
    rng = np.random.default_rng(21)
    g = Guidance()
    for k in range(3000):
        a = rng.normal(0.0, 20.0, 3)
        b = a + rng.normal(0.0, 15.0, 3) * ([1.0, 1.0, 0.1] if k % 3 else [0.01, 0.01, 1.0])
        pos = a + rng.uniform(-0.3, 1.3) * (b - a) + rng.normal(0.0, 3.0, 3)
        v_end, v_start = (0.0, 0.0) if k % 2 else rng.uniform(0.0, 3.0, 2)
        v, passed = g._follow(pos, a, b, v_end, v_start)
        v_ref, passed_ref, xt_ref, vat_ref = _follow_reference(g, pos, a, b, v_end, v_start)
        np.testing.assert_allclose(v, v_ref, rtol=0, atol=1e-12)
        assert passed == passed_ref
        assert g._xtrack == pytest.approx(xt_ref, abs=1e-12)
        assert g._v_at == pytest.approx(vat_ref, abs=1e-12)
