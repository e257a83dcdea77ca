"""The plant library: kinematics, ground, crash, actuators, faults, wind, sensors."""

import dataclasses
import math

import numpy as np
import pytest

from autopilot.lib import model
from autopilot.lib.frames import body_to_ned
from autopilot.lib.model import S, U
from autopilot.lib.units import FT_TO_M
from sitl.faults import (
    ActuatorFault,
    ActuatorMode,
    FaultSchedule,
    ModelFault,
    SensorFault,
    SensorMode,
)
from sitl.plant import InitialCondition, NavSensor, Plant, PlantConfig
from sitl.wind import WindConfig

HOVER = model.load("hover")
STEP = 20_000  # a 50 Hz control period, us


def fly(plant: Plant, u, seconds: float, step_us: int = STEP):
    out = []
    for _ in range(int(round(seconds * 1e6 / step_us))):
        plant.set_command(u, armed=True)
        plant.advance(step_us)
        out.append(plant.truth())
    return out


def test_straight_trimmed_flight_east_at_10_fps_ends_east_by_the_expected_distance():
    # Given the vehicle trimmed at u = 10 ft/s, heading 90 deg, 50 m up
    x_ss, u_ss = model.trim(HOVER, 10.0)
    plant = Plant(initial=InitialCondition.trimmed(HOVER, 50.0, (10.0, 0, 0), 0.0, math.pi / 2))
    # When it holds the trim inputs for 20 s
    fly(plant, u_ss, 20.0)
    t = plant.truth()
    # Then it is east of home by 20 s of its ground velocity (eq. 44 of the trim attitude)
    v_ned = body_to_ned(x_ss[S.phi], x_ss[S.theta], math.pi / 2) @ (x_ss[S.u:S.w + 1] * FT_TO_M)
    expected = np.array([0.0, 0.0, -50.0]) + 20.0 * v_ned
    assert v_ned[1] == pytest.approx(10 * FT_TO_M, rel=1e-3)  # 3.048 m/s east
    np.testing.assert_allclose(t.pos_ned_m, expected, atol=1e-3)
    assert t.psi_rad == pytest.approx(math.pi / 2, abs=1e-9)
    assert not t.crashed and not t.on_ground


def test_heading_follows_the_yaw_rate():
    x_ss, u_ss = model.trim(HOVER, 0, 0, 0, 0.2)
    plant = Plant(initial=InitialCondition(alt_m=20.0, x=tuple(x_ss)))
    fly(plant, u_ss, 5.0)
    assert plant.truth().psi_rad == pytest.approx(1.0, abs=1e-6)


def test_rests_on_the_ground_until_the_collective_lifts_it():
    plant = Plant()
    t0 = plant.truth()
    assert t0.on_ground and t0.alt_m == 0.0
    fly(plant, [0.3, -0.2, 0.1, 0.0], 2.0)  # cyclic and pedal, no collective
    t = plant.truth()
    assert t.on_ground and np.all(t.x == 0.0) and np.all(t.pos_ned_m == 0.0)
    fly(plant, [0, 0, 0, 0.2], 2.0)
    t = plant.truth()
    assert not t.on_ground and t.alt_m > 1.0 and not t.crashed


def test_disarmed_on_the_ground_never_lifts_off():
    plant = Plant()
    plant.set_command([0, 0, 0, 1.0], armed=False)
    plant.advance(2_000_000)
    assert plant.truth().on_ground


def test_gentle_touchdown_lands_and_fast_one_crashes():
    # gentle: from 1 m descending at 0.5 m/s (w > 0 is down)
    x, u = model.trim(HOVER, 0, 0, 0.5 / FT_TO_M)
    plant = Plant(initial=InitialCondition(alt_m=1.0, x=tuple(x)))
    fly(plant, u, 3.0)
    t = plant.truth()
    assert t.on_ground and not t.crashed and t.alt_m == 0.0
    # fast: 3 m/s down
    x, u = model.trim(HOVER, 0, 0, 3.0 / FT_TO_M)
    plant = Plant(initial=InitialCondition(alt_m=1.0, x=tuple(x)))
    fly(plant, u, 3.0)
    t = plant.truth()
    assert t.crashed and "touched down at 3.00 m/s" in t.crash_reason
    # and the crash is latched: full collective does nothing
    before = t.pos_ned_m.copy()
    fly(plant, [0, 0, 0, 1.0], 1.0)
    assert plant.truth().crashed and np.all(plant.truth().pos_ned_m == before)


def test_disarmed_in_the_air_falls_and_crashes():
    plant = Plant(initial=InitialCondition.airborne(5.0))
    plant.set_command([0, 0, 0, 0], armed=False)
    plant.advance(3_000_000)
    assert plant.truth().crashed


def test_open_loop_hover_diverges_into_a_crash():
    # the hover instability (0.31 rad/s) with a small initial velocity, no control
    plant = Plant(initial=InitialCondition.airborne(200.0, (2.0, 0, 0)))
    fly(plant, [0, 0, 0, 0], 60.0)
    t = plant.truth()
    assert t.crashed and "attitude" in t.crash_reason


def test_inputs_are_clamped_and_non_finite_commands_rejected():
    plant = Plant(initial=InitialCondition.airborne(50.0))
    assert plant.set_command([2.0, -3.0, 0.5, 0.0], armed=True)
    assert plant.u_cmd.tolist() == [1.0, -1.0, 0.5, 0.0]
    assert not plant.set_command([np.nan, 0, 0, 0], armed=True)
    assert not plant.set_command([0, np.inf, 0, 0], armed=True)
    assert plant.rejected_commands == 2
    assert plant.u_cmd.tolist() == [1.0, -1.0, 0.5, 0.0]  # the last good command stands
    plant.advance(STEP)
    assert np.all(np.isfinite(plant.truth().x))


def test_actuator_rate_limit_slews_the_input():
    plant = Plant(config=PlantConfig(act_rate_per_s=2.0), initial=InitialCondition.airborne(50))
    plant.set_command([0, 0, 0, 1.0], armed=True)
    plant.advance(100_000)  # 0.1 s at 2 /s
    assert plant.truth().u_applied[U.d_col] == pytest.approx(0.2)


def test_advance_takes_exact_and_partial_steps():
    plant = Plant(initial=InitialCondition.airborne(50.0))
    for dt in (20_000, 7_000, 1, 333_333):
        t0 = plant.truth().t_us
        plant.advance(dt)
        assert plant.truth().t_us == t0 + dt


def test_physics_rate_converges():
    # the same 2 s at 1 kHz and 4 kHz agree closely (exact ZOH on a piecewise-constant input)
    def run(rate):
        p = Plant(config=PlantConfig(rate_hz=rate), initial=InitialCondition.airborne(
            50.0, (3.0, 1.0, 0.0), (0.05, 0.0, 0.1)))
        fly(p, [0.05, -0.05, 0.1, 0.02], 2.0)
        return p.truth()

    a, b = run(1000), run(4000)
    np.testing.assert_allclose(a.x, b.x, atol=1e-9)
    np.testing.assert_allclose(a.pos_ned_m, b.pos_ned_m, atol=1e-6)


def _pair(schedule: FaultSchedule, u, ic=None, seconds=4.0):
    ic = ic or InitialCondition.airborne(100.0, (3.0, 0.0, 0.0))
    clean, faulty = Plant(initial=ic), Plant(initial=ic, faults=schedule)
    return fly(clean, u, seconds), fly(faulty, u, seconds)


@pytest.mark.parametrize("fault", [
    ModelFault("Xu", 3.0, 2_000_000),
    ModelFault("Ac", 5.0, 2_000_000),
    ModelFault("Alon", 0.3, 2_000_000),
    ModelFault("col", 0.05, 2_000_000),
    ModelFault("Xu", 1.0, 2_000_000, ramp_us=1_000_000),
])
def test_model_faults_change_the_dynamics_at_the_time_asked(fault):
    sched = FaultSchedule()
    sched.set_model_fault(fault)
    clean, faulty = _pair(sched, [0.02, 0.1, 0.0, 0.2])
    for c, f in zip(clean, faulty, strict=True):
        if c.t_us <= 2_000_000:
            np.testing.assert_array_equal(c.x, f.x)
            assert f.params == HOVER or c.t_us == 2_000_000
        else:
            assert not np.allclose(c.x, f.x, rtol=0, atol=1e-12), c.t_us
    assert faulty[-1].params != HOVER


def test_collective_loss_of_effectiveness_scales_zcol_and_ncol_together():
    sched = FaultSchedule()
    sched.set_model_fault(ModelFault("col", 0.05, 0))
    p = sched.true_params(HOVER, 1)
    assert p.Zcol == pytest.approx(0.05 * HOVER.Zcol) and p.Ncol == pytest.approx(0.05 * HOVER.Ncol)


def test_ramp_reaches_its_value_at_the_end():
    sched = FaultSchedule()
    sched.set_model_fault(ModelFault("Xu", 1.0, 1_000_000, ramp_us=2_000_000))
    assert sched.true_params(HOVER, 1_000_000).Xu == HOVER.Xu
    assert sched.true_params(HOVER, 2_000_000).Xu == pytest.approx((HOVER.Xu + 1.0) / 2)
    assert sched.true_params(HOVER, 3_000_000).Xu == pytest.approx(1.0)


@pytest.mark.parametrize("mode,value,check", [
    (ActuatorMode.LOCK, 0.0, lambda u: u == pytest.approx(0.2)),
    (ActuatorMode.HARDOVER, -1.0, lambda u: u == -1.0),
    (ActuatorMode.FLOAT, 0.0, lambda u: u == 0.0),
    (ActuatorMode.LOE, 0.5, lambda u: u == pytest.approx(0.25)),
])
def test_actuator_faults_strike_at_their_onset(mode, value, check):
    sched = FaultSchedule()
    sched.set_actuator_fault(ActuatorFault(U.d_col, mode, value, 1_000_000))
    plant = Plant(initial=InitialCondition.airborne(100.0), faults=sched)
    fly(plant, [0, 0, 0, 0.2], 1.0)
    assert plant.truth().u_applied[U.d_col] == pytest.approx(0.2)
    fly(plant, [0, 0, 0, 0.5], 1.0)
    assert check(plant.truth().u_applied[U.d_col])


@pytest.mark.parametrize("mode", [SensorMode.BIAS, SensorMode.DRIFT, SensorMode.FREEZE])
def test_sensor_faults_corrupt_the_measurement_not_the_truth(mode):
    sched = FaultSchedule()
    sched.set_sensor_fault(SensorFault(0, mode, 0.5, 1_000_000))
    ic = InitialCondition.airborne(100.0, (3.0, 0, 0))
    plant = Plant(initial=ic, faults=sched)
    sensor = NavSensor(np.zeros(12), sched, np.random.default_rng(1))
    ref_plant = Plant(initial=ic)
    u = [0.0, 0.05, 0.0, 0.0]
    for k in range(100):
        plant.set_command(u, True)
        ref_plant.set_command(u, True)
        plant.advance(STEP)
        ref_plant.advance(STEP)
        tr = plant.truth()
        np.testing.assert_array_equal(tr.x, ref_plant.truth().x)
        meas = sensor.measure(tr).vel_body_mps[0]
        true_u = tr.vel_body_mps[0]
        if tr.t_us < 1_000_000:
            assert meas == pytest.approx(true_u)
        elif mode == SensorMode.BIAS:
            assert meas == pytest.approx(true_u + 0.5)
        elif mode == SensorMode.DRIFT:
            assert meas == pytest.approx(true_u + 0.5 * (tr.t_us - 1_000_000) * 1e-6)
        elif k > 60:
            assert meas == sensor.faults._frozen[0] and meas != pytest.approx(true_u)


def test_sensor_noise_has_the_configured_spread_and_is_seeded():
    std = np.array([0.05, 0.05, 0.05, 0.005, 0.005, 0.005, 0.002, 0.002, 0.005, 0.05, 0.05, 0.1])
    plant = Plant(initial=InitialCondition.airborne(50.0))

    truth = plant.truth()

    def draws(seed, times=range(4000)):
        s = NavSensor(std, FaultSchedule(), np.random.default_rng(seed))
        return np.array([np.concatenate([m.vel_body_mps, m.rates_radps, m.euler_rad,
                                         m.pos_ned_m]) for m in
                         (s.measure(dataclasses.replace(truth, t_us=t)) for t in times)])

    a, b = draws(7), draws(7)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a.std(axis=0), std, rtol=0.06)
    # one reading per sample time: read again at the same time (a lockstep retry's answer, the
    # idle re-send), the same values, and the stream after it is not shifted
    again = draws(7, [0, 0, 0, 1, 1, 2])
    np.testing.assert_array_equal(again, a[[0, 0, 0, 1, 1, 2]])


def test_aerodynamics_see_the_air_relative_velocity():
    # Given a 5 m/s wind from the north and the trim for 5 m/s of airspeed, heading north
    air_fps = 5.0 / FT_TO_M
    x_air, u_ss = model.trim(HOVER, air_fps)
    wind_ned = np.array([-5.0, 0.0, 0.0])  # the air moves south
    wind_b = body_to_ned(x_air[S.phi], x_air[S.theta], 0.0).T @ wind_ned / FT_TO_M
    x0 = x_air.copy()
    x0[S.u:S.w + 1] += wind_b  # ground velocity = air-relative velocity + wind
    assert abs(x0[S.u]) < 0.05  # hardly any speed over the ground: the airspeed is all wind
    ic = InitialCondition(alt_m=50.0, x=tuple(x0))
    # When the trim inputs are held, the helicopter hangs over the same point ...
    windy = Plant(initial=ic, wind=WindConfig(speed_mps=5.0, from_deg=0.0))
    fly(windy, u_ss, 10.0)
    np.testing.assert_allclose(windy.truth().x, x0, atol=1e-9)
    v_ground = body_to_ned(x0[S.phi], x0[S.theta], 0.0) @ x0[S.u:S.w + 1] * FT_TO_M
    np.testing.assert_allclose(windy.truth().pos_ned_m, [0, 0, -50.0] + 10.0 * v_ground,
                               atol=1e-6)
    assert np.linalg.norm(v_ground[:2]) < 0.01  # hangs over the same point (to 1 cm/s)
    # ... while in calm air the same state and inputs are not an equilibrium at all
    calm = Plant(initial=ic)
    fly(calm, u_ss, 1.0)
    assert np.abs(calm.truth().x - x0).max() > 0.1


def test_turbulence_is_seeded_and_off_by_default():
    def run(seed, cfg):
        p = Plant(initial=InitialCondition.airborne(50.0), wind=cfg,
                  rng=np.random.default_rng(seed))
        fly(p, [0, 0, 0, 0], 1.0)
        return p.truth().x

    calm = run(1, None)
    np.testing.assert_array_equal(calm, np.zeros(13))
    turb = WindConfig(turb_mps=1.0)
    np.testing.assert_array_equal(run(3, turb), run(3, turb))
    assert not np.allclose(run(3, turb), run(4, turb))
    assert np.abs(run(3, turb)).max() > 1e-3


def test_turbulence_sampler_gives_the_gusts_of_the_step_by_step_recursion():
    """Wind.sample runs g <- a g + sigma sqrt(1 - a^2) n per step as one filter call: for a
    seed, the very same gusts (bit for bit) as the plain loop it replaced."""
    import math

    from sitl.wind import V_MIN_MPS, Wind

    def loop_sample(state, rng, cfg, n, h, v):  # the sampler as first written
        a = math.exp(-max(v, V_MIN_MPS) * h / cfg.length_m)
        drive = cfg.turb_mps * math.sqrt(1.0 - a * a) * rng.standard_normal((n, 3))
        out = np.empty((n, 3))
        g = state[0]
        for k in range(n):
            g = a * g + drive[k]
            out[k] = g
        state[0] = g
        return out

    cfg = WindConfig(speed_mps=3.0, from_deg=40.0, turb_mps=1.5, length_m=30.0)
    wind = Wind(cfg, np.random.default_rng(11))
    ref_rng, state = np.random.default_rng(11), [np.zeros(3)]
    plan = np.random.default_rng(0)
    for _ in range(200):
        n, v = int(plan.integers(1, 51)), float(plan.uniform(0.0, 20.0))
        got = wind.sample(n, 1e-3, v)
        want = loop_sample(state, ref_rng, cfg, n, 1e-3, v) + wind.steady_ned
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(wind.gust_ned, state[0])


def test_quaternion_round_trip():
    from autopilot.lib.frames import euler_from_quaternion, quaternion_from_euler

    rng = np.random.default_rng(5)
    for _ in range(100):
        e = rng.uniform([-1.5, -1.5, -3.1], [1.5, 1.5, 3.1])
        q = quaternion_from_euler(*e)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(euler_from_quaternion(q), e, atol=1e-9)


def test_a_held_input_integrates_as_the_per_step_matrix_does():
    """The summed matrix of a held input (PlantConfig.held_fast, the default) against the
    per-step stacked matrix it stands for: a varying command flown for 20 s in a steady wind,
    with a model fault on the way, takes the same trajectory to round-off. Measured: states
    5e-14 ft/s, position and heading 3e-14."""
    _, u_ss = model.trim(HOVER, 5.0)
    runs = []
    for held in (True, False):
        faults = FaultSchedule()
        faults.set_model_fault(ModelFault("Xu", 1.0, start_us=8_000_000))
        p = Plant(config=PlantConfig(held_fast=held), faults=faults,
                  initial=InitialCondition.trimmed(HOVER, 50.0, (5.0, 0, 0)),
                  wind=WindConfig(speed_mps=3.0, from_deg=40.0))
        r = np.random.default_rng(11)
        traj = []
        for k in range(1000):
            p.set_command(u_ss + 0.02 * np.sin(0.05 * k + np.arange(4)) +
                          0.005 * r.standard_normal(4), armed=True)
            p.advance(STEP if k % 7 else STEP + 500)  # a partial step now and then
            t = p.truth()
            traj.append(np.concatenate([t.x, t.pos_ned_m, [t.psi_rad]]))
        runs.append(np.array(traj))
    fast, ref = runs
    assert not np.array_equal(fast, ref[0])  # it flew
    np.testing.assert_allclose(fast[:, :13], ref[:, :13], rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast[:, 13:], ref[:, 13:], rtol=0, atol=1e-9)
    assert np.ptp(ref[:, 13]) > 10.0  # it went somewhere (m)


def test_the_sensor_reads_the_channels_it_always_read():
    """NavSensor.measure (the readings filled into one buffer) against the expressions it
    replaced, bit for bit: the velocity in m/s, the rates, the attitude with the heading, the
    position, plus the seeded noise; the specific force from the state derivative and gravity."""
    plant = Plant(initial=InitialCondition.trimmed(HOVER, 30.0, (8.0, 1.0, -0.5), 0.1, 0.7))
    fly(plant, model.trim(HOVER, 8.0, 1.0, -0.5, 0.1)[1], 1.3)
    t = plant.truth()
    noise = np.linspace(0.01, 0.1, 12)
    nav = NavSensor(noise, FaultSchedule(), np.random.default_rng(5)).measure(t)
    draw = np.random.default_rng(5).standard_normal(12)
    y = np.concatenate([t.vel_body_mps, t.x[S.p:S.r + 1], t.euler_rad, t.pos_ned_m]) \
        + noise * draw
    got = np.concatenate([nav.vel_body_mps, nav.rates_radps, nav.euler_rad, nav.pos_ned_m])
    np.testing.assert_array_equal(got, y)
    phi, th = t.x[S.phi], t.x[S.theta]
    g_body = HOVER.g * np.array([-math.sin(th), math.sin(phi) * math.cos(th),
                                 math.cos(phi) * math.cos(th)])
    np.testing.assert_array_equal(nav.accel_body_mps2, (t.xdot[S.u:S.w + 1] - g_body) * FT_TO_M)
    assert abs(t.psi_rad - 0.7) > 0.05  # the heading moved: psi is the truth's, not a constant


def test_the_kinematics_rotation_is_body_to_ned():
    """The plant's NED velocity (three rotations) against frames.body_to_ned_many (the
    expanded matrix), over attitudes up to 80 degrees and every heading: equal to 1e-15 of
    the speed."""
    from autopilot.lib.frames import body_to_ned_many
    from sitl.plant import _ned_velocity

    rng = np.random.default_rng(9)
    n = 4000
    phi, th = rng.uniform(-1.4, 1.4, n), rng.uniform(-1.4, 1.4, n)
    psi = rng.uniform(-math.pi, math.pi, n)
    u, v, w = rng.normal(0.0, 10.0, (3, n))
    out = np.empty((n, 3))
    _ned_velocity(np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi),
                  u, v, w, out)
    ref = np.column_stack(body_to_ned_many(phi, th, psi, u, v, w))
    speed = np.sqrt(u * u + v * v + w * w)[:, None]
    assert np.max(np.abs(out - ref) / speed) < 1e-15 * 4
