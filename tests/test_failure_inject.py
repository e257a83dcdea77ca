"""MAV_CMD_INJECT_FAILURE the PX4 way: PX4's failure units and types onto the plant's faults.

The mapping (sitl.failure_inject) is checked against the plant's own parameter table and fault
schedule; then MAVSDK's failure plugin (the native binding) injects an actuator fault through
the vehicle, and the plant holds it (its FLT_ parameters, its STATUSTEXT); bad units, types
and instances are refused with nothing changed.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.params import ParamStore
from gcs_tools.gcs import CommandFailed
from sitl import failure_inject, sim_params
from sitl.faults import ACTUATOR_CHANNELS, SENSOR_CHANNELS, ActuatorMode, SensorMode

R = mavlink
INJECT = R.MAV_CMD_INJECT_FAILURE


def _apply(inj) -> tuple[ParamStore, object]:
    """The assignments set on a fresh plant table, and the schedule built from it."""
    store = ParamStore(sim_params.TABLE)
    for name, value in inj.assignments:
        res = store.set(name, value)
        assert res.ok, res.reason  # every value the table maps to is in its range
    return store, sim_params.fault_schedule(store, 1_000_000)


def test_servo_units_map_onto_the_actuator_channels_as_px4_numbers_instances():
    inj = failure_inject.resolve(R.FAILURE_UNIT_SYSTEM_SERVO, R.FAILURE_TYPE_STUCK, 4)
    assert inj.result == R.MAV_RESULT_ACCEPTED
    _, sched = _apply(inj)
    dcol = ACTUATOR_CHANNELS.index("DCOL")
    assert list(sched.actuator) == [dcol]  # instance 4 (1-based) is d_col, alone
    assert sched.actuator[dcol].mode == ActuatorMode.LOCK
    expect = {R.FAILURE_TYPE_OFF: ActuatorMode.FLOAT, R.FAILURE_TYPE_WRONG: ActuatorMode.HARDOVER,
              R.FAILURE_TYPE_SLOW: ActuatorMode.LOE}
    for ftype, mode in expect.items():
        _, sched = _apply(failure_inject.resolve(R.FAILURE_UNIT_SYSTEM_SERVO, ftype, 0))
        assert sorted(sched.actuator) == [0, 1, 2, 3]  # instance 0: every servo
        assert {f.mode for f in sched.actuator.values()} == {mode}
    # OK clears the instance's channel (mode 0) and only it
    ok = failure_inject.resolve(R.FAILURE_UNIT_SYSTEM_SERVO, R.FAILURE_TYPE_OK, 2)
    assert ok.result == R.MAV_RESULT_ACCEPTED and ok.assignments == (("FLT_DLON_MODE", 0),)


def test_sensor_and_motor_units_map_onto_sensor_faults_and_collective_effectiveness():
    _, sched = _apply(failure_inject.resolve(R.FAILURE_UNIT_SENSOR_GPS, R.FAILURE_TYPE_STUCK, 1))
    assert {SENSOR_CHANNELS[c] for c in sched.sensor} == {"N", "E"}
    assert {f.mode for f in sched.sensor.values()} == {SensorMode.FREEZE}
    _, sched = _apply(failure_inject.resolve(R.FAILURE_UNIT_SENSOR_GYRO, R.FAILURE_TYPE_WRONG, 0))
    assert {SENSOR_CHANNELS[c] for c in sched.sensor} == {"P", "Q", "R"}
    assert all(f.mode == SensorMode.BIAS and f.value > 0 for f in sched.sensor.values())
    store, sched = _apply(failure_inject.resolve(R.FAILURE_UNIT_SYSTEM_MOTOR,
                                                 R.FAILURE_TYPE_SLOW, 1))
    assert sched.model["col"].value == pytest.approx(0.5)
    clear = failure_inject.resolve(R.FAILURE_UNIT_SYSTEM_MOTOR, R.FAILURE_TYPE_OK, 0)
    for name, value in clear.assignments:
        assert store.set(name, value).ok
    assert not sim_params.fault_schedule(store, 0).model


@pytest.mark.parametrize(("p", "result", "says"), [
    ((42, R.FAILURE_TYPE_STUCK, 0), R.MAV_RESULT_DENIED, "unit 42 does not exist"),
    ((R.FAILURE_UNIT_SYSTEM_SERVO, 9, 0), R.MAV_RESULT_DENIED, "type 9 does not exist"),
    ((math.nan, 1, 0), R.MAV_RESULT_DENIED, "unit nan"),
    ((101.5, 1, 0), R.MAV_RESULT_DENIED, "unit 101.5"),
    ((R.FAILURE_UNIT_SYSTEM_SERVO, R.FAILURE_TYPE_STUCK, 5), R.MAV_RESULT_DENIED, "4 instance"),
    ((R.FAILURE_UNIT_SYSTEM_SERVO, R.FAILURE_TYPE_STUCK, -1), R.MAV_RESULT_DENIED, "instance"),
    ((R.FAILURE_UNIT_SYSTEM_MOTOR, R.FAILURE_TYPE_OFF, 0), R.MAV_RESULT_UNSUPPORTED, "no such"),
    ((R.FAILURE_UNIT_SENSOR_ACCEL, R.FAILURE_TYPE_STUCK, 0), R.MAV_RESULT_UNSUPPORTED,
     "no equivalent"),
    ((R.FAILURE_UNIT_SENSOR_GPS, R.FAILURE_TYPE_OFF, 0), R.MAV_RESULT_UNSUPPORTED, "no such"),
    ((R.FAILURE_UNIT_SYSTEM_SERVO, R.FAILURE_TYPE_INTERMITTENT, 1), R.MAV_RESULT_UNSUPPORTED,
     "no such"),
])
def test_what_does_not_exist_is_denied_and_what_the_plant_cannot_model_unsupported(p, result,
                                                                                    says):
    inj = failure_inject.resolve(*(float(v) for v in p))
    assert inj.result == result and inj.assignments == ()
    assert says in inj.text


# -- over MAVLink: MAVSDK's failure plugin through the vehicle to the plant -------------------

def _flt(s) -> dict[str, float]:
    return {k: v for k, v in s.gcs.param.get_all(component=25).items() if k.startswith("FLT_")}


async def _mavsdk_inject(port: int, injections: list[tuple[str, str, int]]) -> list[str]:
    """Each (unit, type, instance) by MAVSDK's failure plugin: 'SUCCESS' or the error's result."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.failure import FailureAsync, FailureError, FailureType, FailureUnit

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    out = []
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        drone = await sdk.first_autopilot(timeout_s=30.0)
        failure = FailureAsync(drone)
        for unit, ftype, instance in injections:
            try:
                await failure.inject(FailureUnit[unit], FailureType[ftype], instance)
                out.append("SUCCESS")
            except FailureError as e:
                out.append(e.result.name if hasattr(e.result, "name") else str(e.result))
    return out


@pytest.mark.timeout(300)
def test_mavsdk_failure_plugin_injects_a_servo_fault_the_plant_applies_and_clears(stack):
    pytest.importorskip("mavsdk.asyncio")
    s = stack()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:  # a port free now
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    s.autopilot.stop()  # again with a second GCS link: MAVSDK's
    s.start_autopilot("--gcs", f"udpout:127.0.0.1:{port}")
    before = _flt(s)
    assert before["FLT_DCOL_MODE"] == 0
    results = asyncio.run(asyncio.wait_for(_mavsdk_inject(port, [
        ("SYSTEM_SERVO", "STUCK", 4),  # d_col locked in place
        ("SYSTEM_MOTOR", "OFF", 1),  # no model of a rotor that stops: UNSUPPORTED
    ]), 120.0))
    assert results == ["SUCCESS", "UNSUPPORTED"], results
    after = _flt(s)
    assert after["FLT_DCOL_MODE"] == int(ActuatorMode.LOCK)
    changed = {k for k in after if after[k] != before[k]}
    assert changed <= {"FLT_DCOL_MODE", "FLT_DCOL_VAL", "FLT_DCOL_T"}, changed
    texts = [t for _, _, _, t in s.gcs.statustexts]
    assert any("actuator DCOL lock" in t for t in texts), texts  # the plant built the fault
    # FAILURE_TYPE_OK clears it
    results = asyncio.run(asyncio.wait_for(_mavsdk_inject(port, [
        ("SYSTEM_SERVO", "OK", 4)]), 120.0))
    assert results == ["SUCCESS"]
    assert _flt(s)["FLT_DCOL_MODE"] == 0


@pytest.mark.timeout(300)
def test_bad_injections_are_refused_with_a_reason_and_change_nothing(stack):
    s = stack()
    before = _flt(s)
    cases = [((42, 2, 0), R.MAV_RESULT_DENIED, "unit 42 does not exist"),
             ((102, 12, 0), R.MAV_RESULT_DENIED, "type 12 does not exist"),
             ((102, 2, 9), R.MAV_RESULT_DENIED, "instance"),
             ((101, 1, 0), R.MAV_RESULT_UNSUPPORTED, "motor off")]
    for p, result, says in cases:
        t0 = time.monotonic()
        assert s.gcs.command_long(INJECT, *p, component=1) == result, p
        # the plant's reason, routed to the GCS ahead of the ACK the vehicle relays
        assert any(says in t for t in s.gcs.statustexts_since(t0)), s.gcs.statustexts_since(t0)
    # PX4's gate: SYS_FAILURE_EN = 0 refuses, and nothing reaches the plant
    assert s.gcs.param.set("SYS_FAILURE_EN", 0) == 0
    assert s.gcs.command_long(INJECT, 102, 2, 4, component=1) == R.MAV_RESULT_DENIED
    assert _flt(s) == before
    assert s.gcs.param.set("SYS_FAILURE_EN", 1) == 1
    # and COMMAND_INT carries it the same way (PX4 reads param1..3 of either)
    assert s.gcs.param.get("FLT_DPED_MODE", component=25) == 0
    with s.gcs.subscribe(["COMMAND_ACK"], lambda m: m.command == INJECT) as w:  # (then send)
        s.gcs.send("command_int", 1, 1, 0, INJECT, 0, 0, 102, 4, 3, 0, 0, 0, 0.0)
        ack = w.get(10.0)
    assert ack is not None and ack.result == 0, ack
    assert s.gcs.param.get("FLT_DPED_MODE", component=25) == int(ActuatorMode.HARDOVER)
    # the ground station's own call (gs.faults.inject_failure), by name
    s.gcs.faults.inject_failure("gps", "wrong", 1)
    assert s.gcs.param.get("FLT_SN_MODE", component=25) == int(SensorMode.BIAS)
    with pytest.raises(CommandFailed, match="UNSUPPORTED"):
        s.gcs.faults.inject_failure("motor", "off")
    with pytest.raises(ValueError, match="known: sensor_gyro"):
        s.gcs.faults.inject_failure("rotor", "off")
