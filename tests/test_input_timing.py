"""Late commands in real time: the filter must know which input the plant held.

In real time a command reaches the plant a few milliseconds after the measurement it answers;
when it misses the plant's next integration step, the old command is held for one more sensor
period. A filter that assumes every command applied at once reads the mismatch as changed
input gains (false Ncol and Alon faults, seen in real-time flights). The plant reports what it
held (sitl.server: HIL_ACTUATOR_CONTROLS with APPLIED_FLAG); FlightCore.step(applied=...)
predicts with those pieces. Here the same thing in process, deterministic: every second
command 10 ms late (half a control period), the nominal double circle.
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.core import CoreConfig, FlightCore
from autopilot.guidance import Guidance
from autopilot.messages import Measurement
from gcs_tools import scenario as sc


def fly_with_late_commands(tell_the_filter: bool, seconds: float = 40.0) -> FlightCore:
    scn = sc.load("nominal")
    nominal, plant, sensor = sc.plant_and_sensor(scn)
    core = FlightCore(nominal, CoreConfig(rate_hz=50))
    guidance = Guidance(sc.build_mission(scn))
    guidance.start()
    u_old, held, k = np.zeros(4), None, 0
    while plant.s.t_us < seconds * 1e6:
        truth = plant.truth()
        assert not truth.crashed, truth.crash_reason
        nav = sensor.measure(truth)
        meas = Measurement.from_si(truth.t_s, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        sp, _ = guidance.update(truth.t_s, nav.pos_ned_m, nav.vel_ned_mps, nav.euler_rad,
                                truth.on_ground)
        out = core.step(meas, sp, landed=truth.on_ground, excite=-nav.pos_ned_m[2] > 3.0,
                        applied=held if tell_the_filter else None)
        u_new, t = out.command.u.copy(), truth.t_s
        if k % 2 == 0:  # late: the old command for the first 10 ms
            plant.set_command(u_old, True)
            plant.advance(10_000)
            plant.set_command(u_new, True)
            plant.advance(10_000)
            held = [(t + 0.01, u_old), (t + 0.02, u_new)]
        else:
            plant.set_command(u_new, True)
            plant.advance(20_000)
            held = [(t + 0.02, u_new)]
        u_old, k = u_new, k + 1
    return core


@pytest.mark.parametrize("tell", [False, True])
def test_late_commands_are_false_faults_unless_the_filter_is_told(tell):
    core = fly_with_late_commands(tell)
    ncol = core.ekf.theta_belief()[0][core.config.theta_names.index("Ncol")]
    if tell:
        assert core.faults_raised == [], core.faults_raised
        assert ncol == pytest.approx(3.0, rel=0.05)
    else:  # what the real-time flights showed before the plant reported its inputs
        assert core.faults_raised, "late commands went unnoticed: the test lost its point"
        assert set(core.faults_raised) <= {"Ncol", "Alon", "Zcol", "Ac", "Xu"}
