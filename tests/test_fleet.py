"""Several vehicles against one ground station (gcs_tools.procs.launch_fleet): system ids
1..N, a plant+autopilot pair each on its own ports, all reporting to one ground-station port,
each addressed through GroundStation.vehicle(sysid). Real processes, lockstep, waits on messages.
"""

from __future__ import annotations

import concurrent.futures
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_tools import mission_files
from gcs_tools.gcs import GroundStation
from gcs_tools.procs import _LISTEN_RE, IDLE_PACE, MAX_VEHICLES, Proc, launch_fleet

HOME = mission_files.DEFAULT_HOME
PLANT = 25


@pytest.mark.timeout(600)
def test_three_vehicles_fly_their_missions_at_once_each_addressed_by_its_system_id(tmp_path):
    items = mission_files.double_circle(*HOME, speed_mps=3.0)
    # paced on the ground (IDLE_PACE): three idle vehicles no longer run flat out while the
    # identities, the arming of one and the heartbeats of the others are waited for
    with launch_fleet(tmp_path, 3, autopilot_args=IDLE_PACE) as fleet:
        v1, v2, v3 = fleet[1], fleet[2], fleet[3]
        for sysid, v in fleet.vehicles.items():
            hb = v.last("HEARTBEAT")
            assert hb.get_srcSystem() == sysid and hb.type == mavlink.MAV_TYPE_HELICOPTER
            # the plant behind each autopilot answers as that vehicle's component 25
            assert v.param.get("SIM_CRASH_VZ", PLANT) > 0
            assert v.last("HEARTBEAT", component=PLANT).get_srcSystem() == sysid
        # a command to one vehicle moves that vehicle only (all share the port)
        v2.action.arm()
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        v2.wait_message("HEARTBEAT", lambda m: m.base_mode & armed, timeout_s=10, component=1)
        for other in (v1, v3):  # their next heartbeats, after vehicle 2's armed one
            assert not other.wait_message("HEARTBEAT", timeout_s=10, component=1).base_mode \
                & armed
        v2.action.disarm()
        v2.wait_message("HEARTBEAT", lambda m: not m.base_mode & armed, timeout_s=10,
                        component=1)
        # missions differ per vehicle: vehicle 3 flies the circle at another speed
        v3_items = mission_files.double_circle(*HOME, speed_mps=2.0)
        for v, its in ((v1, items), (v2, items), (v3, v3_items)):
            v.mission.upload(its)
        assert len(v3.mission.download()) == len(v3_items)
        assert [i.param2 for i in v1.mission.download()] == [i.param2 for i in items]
        flights = ((v1, items), (v2, items), (v3, v3_items))
        for v, _ in flights:
            v.action.arm()
        # all three started before any is waited for; each waited for in its own thread (a
        # vehicle may land before another is looked at)
        with concurrent.futures.ThreadPoolExecutor(3) as pool:
            done = [pool.submit(v.mission.wait_complete, timeout_s=400, last_seq=len(its) - 1)
                    for v, its in flights if v.mission.start() is None]
            for f in done:
                f.result()
        for v, _ in flights:
            v.wait_message("EXTENDED_SYS_STATE",
                           lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                           timeout_s=60, component=1)
            assert not any("CRASH" in t for t in v.statustexts_since(0.0))
        assert fleet.processes[1]["plant_port"] != fleet.processes[2]["plant_port"]
        assert "XU_EST" in {n for _, n in v3.named_values}
    for p in fleet.processes.values():  # every process stopped
        assert p["sitl"].popen.poll() is not None and p["autopilot"].popen.poll() is not None


@pytest.mark.parametrize("n", [0, -1, MAX_VEHICLES + 1, 2.5])
def test_a_vehicle_count_out_of_range_is_refused_before_anything_starts(tmp_path, n):
    with pytest.raises(ValueError, match="out of range"), launch_fleet(tmp_path, n):
        pass
    assert list(tmp_path.iterdir()) == []


def test_a_plant_system_id_out_of_range_is_refused(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sitl.cli", "--sysid", "0", "--port", "0",
                        "--params", str(tmp_path / "p.parm")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "--sysid 0 out of range" in r.stderr
    assert not (tmp_path / "p.parm").exists()
    with GroundStation("udpin:127.0.0.1:0") as gs, pytest.raises(ValueError, match="255"):
        gs.vehicle(255)


def test_two_plants_asked_for_the_same_port_the_second_is_refused_the_first_serves_on(tmp_path):
    with Proc([sys.executable, "-m", "sitl.cli", "--lockstep", "--port", "0", "--sysid", "2",
               "--params", str(tmp_path / "a.parm"), "--rerun", "off"]) as first:
        port = int(first.wait_for_line(_LISTEN_RE, 60).group(2))
        r = subprocess.run([sys.executable, "-m", "sitl.cli", "--port", str(port), "--sysid",
                            "3", "--params", str(tmp_path / "b.parm"), "--rerun", "off"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 1 and f"cannot bind 127.0.0.1:{port}" in r.stderr
        # the first still answers, as system 2
        with GroundStation(f"udpout:127.0.0.1:{port}", target_system=2,
                           target_component=PLANT) as gs:
            assert gs.param.get("SIM_CRASH_VZ", PLANT) > 0
            assert gs.last("PARAM_VALUE", component=PLANT).get_srcSystem() == 2


@pytest.mark.timeout(600)
def test_a_scenario_flies_on_two_vehicles_each_with_its_own_fault_and_noise(tmp_path):
    from gcs_tools import scenario

    scn = scenario.load("fault-case-3")  # the Bell-mixer failure, Ac identified
    # the fleet, not the fault case, is under test here (tests/test_scenarios.py flies the case
    # as shipped): its double circle at 2 m/s rather than 0.5, about 100 simulated seconds a
    # vehicle instead of 280 (in process it completes, Ac within 10 % 1.8 s after the onset)
    assert scn.mission["speed_mps"] == 0.5
    scn.mission = {**scn.mission, "speed_mps": 2.0}
    m = scenario.run_fleet(scn, 2, workdir=tmp_path)
    assert set(m["vehicles"]) == {1, 2} and m["passed"], m
    for k, r in m["vehicles"].items():
        # each flew its fault and found it: Ac within 10 % of its truth within 10 s (the
        # estimate streams at 10 Hz). The "FAULT Ac" STATUSTEXT is one datagram, which a
        # loaded 2-core CI machine lost once on loopback (vehicle 2, all else passed): it is
        # not asserted per vehicle, only that the fleet's ground station heard one
        # (counted from the onset the plant reported: on a loaded machine the fault's
        # PARAM_SETs may reach it after the nominal onset, the simulation running on meanwhile)
        conv = r["params"]["Ac"]["converged_s"]
        assert r["completed"] and conv is not None and conv <= 10.0, (k, r["params"])
        assert r["fault_late_s"] is None or r["fault_late_s"] >= 0.0, r
    assert any("Ac" in r["faults_reported"] for r in m["vehicles"].values()), m
    # the plant's report of the onset is one STATUSTEXT datagram too (None: not heard, the
    # nominal onset used): heard from the fleet
    assert any(r["fault_late_s"] is not None for r in m["vehicles"].values()), m
    # each its own seed: the same mission, different noise
    assert m["vehicles"][1]["rms_path_error_m"] != m["vehicles"][2]["rms_path_error_m"]


@pytest.mark.parametrize("name, value", [("ac", 5.0), ("su", "bias:0.5"), ("dlat", "lock")])
def test_the_harness_reads_each_fault_onset_from_the_plants_own_report(name, value):
    """scenario.plant_onset against the text the plant sends when a fault's parameters are set
    (sitl.sim_params.apply_fault_group, as "SIM: <text>"): the onset it names when that is
    still ahead, the arrival time when the set came late (the plant then starts it at once)."""
    from autopilot.lib.params import ParamStore
    from gcs_tools import scenario
    from gcs_tools.gcs.faults import fault_params, fault_spec
    from sitl import sim_params
    from sitl.faults import FaultSchedule

    kind = {"model": "fault"}.get(fault_spec(name).kind, fault_spec(name).kind)
    for now_s, onset_s, want in ((3.0, 20.25, 20.25), (42.5, 20.25, 42.5)):
        store, sched = ParamStore(sim_params.TABLE), FaultSchedule()
        for pname, v in fault_params(name, value, at_s=onset_s):
            store.set(pname, v)
        text = "SIM: " + sim_params.apply_fault_group(sched, store, fault_spec(name).group,
                                                      int(now_s * 1e6))
        assert scenario.plant_onset(text, now_s) == (kind, want), text
    store.set(fault_params(name, value)[-1][0], 0)  # cleared: no onset
    cleared = "SIM: " + sim_params.apply_fault_group(sched, store, fault_spec(name).group, 0)
    assert scenario.plant_onset(cleared, 1.0) is None, cleared
    assert scenario.plant_onset("SIM: CRASH at t=3.00 s: hard landing", 1.0) is None
