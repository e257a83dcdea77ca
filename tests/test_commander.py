"""The commander (autopilot.vehicle.commander) in process, step by step, no processes: arming
and its pre-arm checks, disarming, mode changes, the land detector, the failsafes.

Written as PX4 tests its failsafe (commander/failsafe/failsafe_test.cpp): given a state, time
advanced in control cycles (the land detector) or to given wall-clock instants (the link
failsafes), then the decision -- accepted or refused and why, the STATUSTEXTs in order, what
guidance must do -- and the state it leaves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot import ap_params
from autopilot.lib.params import ParamStore
from autopilot.vehicle.commander import (
    Commander,
    CommanderConfig,
    LandedState,
    NavAction,
    Readiness,
    Severity,
)

CYCLE = 0.02  # 50 Hz, the default CTRL_RATE_HZ
READY = Readiness(navigation=True, estimator=True)
CLEAR_OFF = 5.0  # m: above 3 x the lift-off height, a lift-off at once armed or not


def cycles(c: Commander, n: int, alt: float, vz: float = 0.0, phase: str = "auto") -> None:
    """n control cycles of the land detector at altitude alt (m), vertical speed vz (down)."""
    for _ in range(n):
        c.detect_landed(alt, vz, phase)


def flying(c: Commander, armed: bool = True) -> Commander:
    """Given: armed (or not) and in the air."""
    if armed:
        assert c.arm(READY).ok
    cycles(c, 1, CLEAR_OFF)
    assert not c.landed
    return c


@pytest.fixture
def c() -> Commander:
    return Commander(CommanderConfig(cycle_s=CYCLE))


def test_the_defaults_are_the_fs_parameters_defaults():
    store = ParamStore(ap_params.TABLE, None)
    assert CommanderConfig.from_params(store, CYCLE) == CommanderConfig()


# -- arming ---------------------------------------------------------------------------------

def test_arming_is_refused_while_a_pre_arm_check_fails_and_says_which(c):
    # Given nothing from the plant yet
    d = c.arm(Readiness(navigation=False, estimator=True))
    assert (d.ok, d.why, d.notices) == (False, "PreArm: no navigation solution from the plant",
                                        ())
    assert not c.armed
    # Given the plant link lost (2 s without a message)
    assert c.plant_link(now_s=12.5, last_rx_s=10.0, navigation=True).texts == ["plant link lost"]
    assert c.arm(READY).why == "PreArm: no navigation solution from the plant"
    assert c.plant_heard().texts == ["plant link back"]
    # Given an estimator without a finite estimate
    assert c.arm(Readiness(navigation=True, estimator=False)).why == \
        "PreArm: estimator not ready"
    # Given the vehicle in the air (disarmed: an airborne start)
    cycles(c, 1, CLEAR_OFF)
    assert c.arm(READY).why == "PreArm: not on the ground"
    assert not c.armed


def test_arming_is_refused_after_landing_with_an_inconsistent_estimator_until_it_is_judged(c):
    # Given a flight whose innovations went inconsistent (mean NIS 100 > FS_EKF_NIS 60) ...
    flying(c)
    texts = []
    for k in range(20):
        texts += c.ekf_health(10.0 + k * CYCLE, 100.0).texts
    assert texts == ["EKF: innovations inconsistent (mean NIS 100)"]
    # ... and a touchdown (the estimator is not judged while touching down)
    cycles(c, 25, 0.05, phase="land")
    assert c.landed
    assert c.disarm().ok
    # When arming: refused
    assert c.arm(READY).why == "PreArm: estimator inconsistent (NIS)"
    # Then, judged on the ground (it rests: nothing to judge), arming is allowed
    assert c.ekf_health(11.0, 100.0).notices == ()
    assert c.arm(READY).ok and c.armed


def test_arming_is_accepted_announced_once_and_forced_past_the_checks(c):
    # Given on the ground, the checks passing
    assert c.prearm(READY) == ""
    d = c.arm(READY)
    assert d.ok and d.texts == ["armed"] and d.notices[0].severity == Severity.INFO
    assert d.nav is None  # not in AUTO.MISSION: nothing to start
    assert c.armed
    # When armed again: accepted, nothing said
    d = c.arm(READY)
    assert d.ok and d.notices == ()
    # Given disarmed and no navigation: force arms anyway
    assert c.disarm().texts == ["disarmed"]
    d = c.arm(Readiness(navigation=False, estimator=False), force=True)
    assert d.ok and c.armed


def test_arming_in_auto_mission_asks_for_the_mission_to_start(c):
    assert c.enter_mode("AUTO.MISSION").texts == ["mode AUTO.MISSION"]
    d = c.arm(READY)
    assert d.ok and d.nav is NavAction.MISSION and d.texts == ["armed"]


def test_disarming_in_the_air_is_refused_unless_forced(c):
    # Given armed and flying
    flying(c)
    # When disarming: refused, still armed
    d = c.disarm()
    assert (d.ok, d.why) == (False, "in the air (force with param2 = 21196)")
    assert c.armed
    # When forced: disarmed
    d = c.disarm(force=True)
    assert d.ok and d.texts == ["disarmed"] and not c.armed
    # When disarmed already: accepted, nothing said
    d = c.disarm()
    assert d.ok and d.notices == ()


def test_disarming_on_the_ground_is_accepted(c):
    assert c.arm(READY).ok
    d = c.disarm()
    assert d.ok and d.texts == ["disarmed"] and not c.armed


# -- modes ----------------------------------------------------------------------------------

def test_on_the_ground_rtl_and_land_are_refused_and_hold_needs_nothing(c):
    assert c.mode == "AUTO.LOITER"
    for name in ("AUTO.RTL", "AUTO.LAND"):
        d = c.request_mode(name)
        assert (d.ok, d.why) == (False, "on the ground")
        assert not c.set_mode(name).ok
    assert c.mode == "AUTO.LOITER"  # unchanged
    d = c.request_mode("POSCTL")
    assert d.ok and d.nav is None  # on the ground there is no position to hold
    assert c.enter_mode("POSCTL").texts == ["mode POSCTL"]
    assert c.enter_mode("POSCTL").notices == ()  # unchanged: not announced again
    assert c.request_mode("AUTO.MISSION").nav is NavAction.MISSION
    assert c.request_mode("AUTO.TAKEOFF").nav is NavAction.TAKEOFF


def test_in_the_air_each_mode_tells_guidance_what_to_do(c):
    flying(c)
    assert c.request_mode("AUTO.LOITER").nav is NavAction.HOLD
    assert c.request_mode("POSCTL").nav is NavAction.HOLD
    assert c.request_mode("AUTO.LAND").nav is NavAction.LAND
    d = c.set_mode("AUTO.RTL")
    assert d.ok and d.nav is NavAction.RTL and d.texts == ["mode AUTO.RTL"]
    assert c.mode == "AUTO.RTL"
    d = c.set_mode("AUTO.RTL")
    assert d.nav is NavAction.RTL and d.notices == ()  # still told, not announced again
    # entering a mode quietly (MISSION_START)
    assert c.enter_mode("AUTO.MISSION", announce=False).notices == ()
    assert c.mode == "AUTO.MISSION"


def test_takeoff_needs_arming_the_ground_and_a_sane_altitude(c):
    assert c.takeoff_check(10.0).why == "not armed"
    assert c.arm(READY).ok
    assert c.takeoff_check(600.0).why == "takeoff altitude 600.0 m out of [0.5, 500]"
    assert c.takeoff_check(0.4).why == "takeoff altitude 0.4 m out of [0.5, 500]"
    assert c.takeoff_check(10.0).ok
    assert c.took_off(10.0).texts == ["takeoff to 10 m"]
    assert c.mode == "AUTO.TAKEOFF"
    cycles(c, 1, CLEAR_OFF, phase="takeoff")
    assert c.takeoff_check(10.0).why == "already flying"


# -- the land detector ----------------------------------------------------------------------

def test_disarmed_altitude_noise_below_1_m_is_not_a_lift_off(c):
    cycles(c, 500, 0.9)  # 10 s at 0.9 m
    assert c.landed and c.landed_state == LandedState.ON_GROUND


def test_armed_a_lift_off_is_0_3_s_above_0_3_m(c):
    assert c.arm(READY).ok
    cycles(c, 14, 0.5, phase="takeoff")  # 0.28 s
    assert c.landed
    cycles(c, 1, 0.5, phase="takeoff")  # 0.30 s
    assert not c.landed and c.landed_state == LandedState.TAKEOFF


def test_rising_before_the_lift_off_is_confirmed_the_states_are_not_held(c):
    # Given armed on the ground, resting: the estimator may hold its states at zero
    assert c.arm(READY).ok
    cycles(c, 5, 0.0)
    assert c.landed and c.resting
    # When it rises at 0.5 m/s (the lift-off is confirmed only 0.3 s above 0.3 m)
    cycles(c, 1, 0.05, vz=-0.5, phase="takeoff")
    # Then it still counts as landed, but not as resting
    assert c.landed and not c.resting
    # nor when one reading of the slow rise is under the "rising" speed (it came back to rest
    # on such readings, and each time the estimator's states went to zero mid-climb)
    cycles(c, 1, 0.05, vz=-0.1, phase="takeoff")
    assert c.landed and not c.resting
    # but settled back on the ground as a landing is (low and slow for 0.5 s, that reading
    # included) it rests again
    cycles(c, 23, 0.05, vz=0.0, phase="takeoff")
    assert not c.resting
    cycles(c, 1, 0.05, vz=0.0, phase="takeoff")
    assert c.resting
    # and disarmed at once
    cycles(c, 1, 0.05, vz=-0.5, phase="takeoff")
    assert not c.resting
    assert c.disarm().ok
    cycles(c, 1, 0.05, vz=0.0)
    assert c.resting


def test_a_single_sample_below_the_lift_off_height_restarts_the_count(c):
    assert c.arm(READY).ok
    cycles(c, 14, 0.5)
    cycles(c, 1, 0.1)  # back down
    cycles(c, 14, 0.5)
    assert c.landed


@pytest.mark.parametrize(("armed", "alt", "lifts_off"), [
    (False, 3.1, True), (False, 2.9, False), (True, 0.95, True), (True, 0.85, False)])
def test_three_times_the_lift_off_height_is_a_lift_off_at_once(c, armed, alt, lifts_off):
    if armed:
        assert c.arm(READY).ok
    cycles(c, 1, alt)
    assert c.landed is not lifts_off


def test_touchdown_is_confirmed_after_0_5_s_on_the_ground_then_a_complete_mission_disarms(c):
    # Given armed, flying a mission, coming down
    flying(c)
    cycles(c, 100, 1.0, vz=0.5, phase="land")
    assert c.landed_state == LandedState.LANDING
    assert c.mission_progress(True).notices == ()  # complete but not landed: still armed
    # When on the ground (below 0.15 m, slower than 0.2 m/s) for 0.48 s: not yet
    cycles(c, 24, 0.1, vz=0.1, phase="land")
    assert not c.landed
    # Then at 0.5 s: landed
    cycles(c, 1, 0.1, vz=0.1, phase="land")
    assert c.landed and c.landed_state == LandedState.ON_GROUND
    assert c.mission_progress(False).notices == ()  # landed, mission not complete: armed
    assert c.armed
    # When the mission is complete: disarmed, and said so
    d = c.mission_progress(True)
    assert d.texts == ["disarmed", "mission complete, landed"]
    assert not c.armed


def test_a_bounce_or_a_descent_still_moving_is_not_a_touchdown(c):
    flying(c)
    cycles(c, 20, 0.1, vz=0.1)
    cycles(c, 1, 0.2, vz=0.1)  # a bounce above 0.15 m
    cycles(c, 20, 0.1, vz=0.1)
    assert not c.landed
    cycles(c, 100, 0.1, vz=0.3)  # sinking at 0.3 m/s: not resting
    assert not c.landed and c.landed_state == LandedState.IN_AIR


def descend(c: Commander, n: int, alt: float, vz: float, asked: float = 0.5) -> None:
    """n landing cycles at altitude alt, vertical speed vz, guidance asking for `asked` down."""
    for _ in range(n):
        c.detect_landed(alt, vz, "land", asked)


def test_ground_contact_rests_the_estimator_0_2_s_after_the_descent_stops():
    # the half second before the land detector confirms: the estimator's model (a faulted
    # Xu 3.0 in it) predicted motion the ground had stopped, ran its velocity away from the
    # measured zero, and the controller put the cyclics at their stops on the ground
    c = flying(Commander(CommanderConfig(cycle_s=CYCLE)))
    descend(c, 50, 0.8, vz=0.5)  # coming down as asked
    assert not c.resting
    descend(c, 9, 0.05, vz=0.02)  # stopped on the ground: 0.18 s
    assert not c.resting
    descend(c, 1, 0.05, vz=0.02)  # 0.2 s
    assert c.resting and not c.landed and c.landed_state == LandedState.LANDING
    descend(c, 15, 0.05, vz=0.02)  # then the land detector confirms, at 0.5 s
    assert c.landed and c.resting


def test_no_ground_contact_before_the_descent_begins_above_0_5_m_or_while_sinking():
    c = flying(Commander(CommanderConfig(cycle_s=CYCLE)))
    # a LAND from a hover at 0.3 m: not moving yet is not the ground (held at rest there, the
    # controller would drive the collective down and drop it)
    descend(c, 50, 0.3, vz=0.0)
    assert not c.resting
    descend(c, 5, 0.3, vz=0.4)  # now coming down
    descend(c, 50, 0.7, vz=0.02)  # stopped above 0.5 m: not the ground either
    assert not c.resting
    descend(c, 50, 0.3, vz=0.2)  # sinking slower than asked, but sinking (0.2 of 0.5 m/s)
    assert not c.resting
    # guidance asking for 0.2 m/s: "stopped" is under 0.1
    descend(c, 50, 0.3, vz=0.12, asked=0.2)
    assert not c.resting
    descend(c, 10, 0.3, vz=0.02, asked=0.2)
    assert c.resting and not c.landed


def test_a_landing_read_through_a_corrected_vertical_speed_is_confirmed_allowing_for_its_noise():
    # a frozen w rebuilt from the height fixes reads 0.1-0.4 m/s of noise at rest (the sensor
    # check's bias filter): the land detector, asking under 0.2 m/s for 0.5 s, never confirmed
    # the landing, and the mission never ended. Told that noise (sd 0.15 m/s here), it allows
    # VZ_SD_K of it; without it the same readings are not a landing, and neither is a descent
    # faster than the allowance
    rng = np.random.default_rng(4)
    vz = 0.15 * rng.standard_normal(200)
    c = flying(Commander(CommanderConfig(cycle_s=CYCLE)))
    for v in vz:
        c.detect_landed(0.05, float(v), "land", 0.3)
    assert not c.landed
    c = flying(Commander(CommanderConfig(cycle_s=CYCLE)))
    for v in vz:
        c.detect_landed(0.05, float(v), "land", 0.3, vz_sd_mps=0.15)
    assert c.landed
    c = flying(Commander(CommanderConfig(cycle_s=CYCLE)))
    for v in vz:
        c.detect_landed(0.05, 0.8 + float(v), "land", 0.3, vz_sd_mps=0.15)
    assert not c.landed


# -- failsafes ------------------------------------------------------------------------------

def test_gcs_loss_holds_then_returns_to_launch_and_the_link_back_ends_it(c):
    # Given armed and flying, a GCS last heard at wall time 100 s (FS_GCS_TIMEOUT 5 s)
    flying(c)
    hb = 100.0
    assert c.gcs_link(104.9, hb, t_s=50.0).notices == ()
    # When 5 s pass: hold (AUTO.LOITER, not announced as a mode change)
    d = c.gcs_link(105.1, hb, t_s=50.0)
    assert d.nav is NavAction.HOLD and d.texts == ["GCS link lost: holding"]
    assert d.notices[0].severity == Severity.CRITICAL
    assert c.gcs_failsafe and c.mode == "AUTO.LOITER"
    # Then FS_GCS_HOLD (10 s of simulation time) later: return to launch
    assert c.gcs_link(115.0, hb, t_s=59.9).notices == ()
    d = c.gcs_link(115.1, hb, t_s=60.0)
    assert d.nav is NavAction.RTL
    assert d.texts == ["mode AUTO.RTL", "GCS link lost: returning to launch"]
    assert c.mode == "AUTO.RTL"
    assert c.gcs_link(130.0, hb, t_s=75.0).notices == ()  # returning: nothing more
    # When the GCS is heard again: the failsafe ends, the mode stays
    d = c.gcs_link(131.0, 130.5, t_s=76.0)
    assert d.texts == ["GCS link back"] and d.nav is None
    assert not c.gcs_failsafe and c.mode == "AUTO.RTL"


def test_gcs_back_before_the_hold_ends_keeps_loitering(c):
    flying(c)
    assert c.gcs_link(106.0, 100.0, t_s=50.0).nav is NavAction.HOLD
    assert c.gcs_link(107.0, 106.5, t_s=51.0).texts == ["GCS link back"]
    assert c.gcs_link(108.0, 107.5, t_s=70.0).notices == ()  # no RTL later
    assert c.mode == "AUTO.LOITER"


def test_a_mode_chosen_during_the_hold_is_not_overridden_by_rtl(c):
    flying(c)
    assert c.gcs_link(106.0, 100.0, t_s=50.0).nav is NavAction.HOLD
    assert c.set_mode("AUTO.LAND").nav is NavAction.LAND  # e.g. from a script
    assert c.gcs_link(120.0, 100.0, t_s=70.0).notices == ()
    assert c.mode == "AUTO.LAND"


@pytest.mark.parametrize("case", ["never heard", "disabled", "disarmed", "landed"])
def test_the_gcs_failsafe_does_not_act(case):
    c = Commander(CommanderConfig(cycle_s=CYCLE, gcs_enable=case != "disabled"))
    if case != "landed":
        flying(c, armed=case != "disarmed")
    else:
        assert c.arm(READY).ok
    last = -math.inf if case == "never heard" else 100.0  # flying from a script is allowed
    for now in (110.0, 200.0, 1000.0):
        assert c.gcs_link(now, last, t_s=now).notices == ()
    assert not c.gcs_failsafe


def test_the_plant_link_is_lost_after_its_timeout_once_and_back_when_heard(c):
    assert c.plant_link(100.0, 0.0, navigation=False).notices == ()  # nothing heard yet
    assert c.plant_link(11.9, 10.0, navigation=True).notices == ()
    d = c.plant_link(12.1, 10.0, navigation=True)
    assert d.texts == ["plant link lost"] and d.notices[0].severity == Severity.CRITICAL
    assert c.plant_lost
    assert c.plant_link(20.0, 10.0, navigation=True).notices == ()  # said once
    assert c.plant_heard().texts == ["plant link back"] and not c.plant_lost
    assert c.plant_heard().notices == ()


def test_estimator_inconsistency_is_reported_above_fs_ekf_nis_and_its_recovery(c):
    flying(c)
    t = 10.0
    said = []
    for _ in range(100):  # 2 s at mean NIS 40: inconsistent by chi-square, below FS_EKF_NIS
        t += CYCLE
        said += c.ekf_health(t, 40.0).texts
    assert said == [] and c.ekf_bad_since is None
    for k in range(100):
        t += CYCLE
        said += c.ekf_health(t, 200.0).texts
        if said and c.ekf_bad_since == t:
            fired = k
    # reported once, as soon as the window's mean (40s giving way to 200s) passes 60
    (text,) = said
    mean = float(text.removeprefix("EKF: innovations inconsistent (mean NIS ").rstrip(")"))
    assert 60.0 < mean < 62.0, text
    assert 10 <= fired <= 15, fired  # about 13 samples of 200 among 87 of 40
    for _ in range(200):  # consistent innovations (8 dof: mean 8) for 4 s
        t += CYCLE
        said += c.ekf_health(t, 8.0).texts
    assert said[1:] == ["EKF: consistent again"] and c.ekf_bad_since is None


def test_an_in_air_restart_arms_and_holds_and_a_plant_restart_disarms_on_the_ground(c):
    d = c.in_air_restart(12.34)
    assert d.nav is NavAction.HOLD
    assert d.texts == ["in-air restart at 12.3 m: armed, holding position"]
    assert c.armed and not c.landed and c.mode == "AUTO.LOITER"
    assert c.disarm().why == "in the air (force with param2 = 21196)"
    c.plant_restarted()
    assert not c.armed and c.landed
