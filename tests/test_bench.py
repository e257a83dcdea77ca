"""heli-gcs bench --quick: every section measured, finite numbers, one history line appended.

Runs the real command (its processes on free loopback ports). Asserts what was measured, never
how fast: wall-clock numbers only have to be finite and positive.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from gcs_tools import bench


def _numbers(o, path=""):
    if isinstance(o, bool) or o is None or isinstance(o, str):
        return
    if isinstance(o, int | float):
        yield path, float(o)
    elif isinstance(o, dict):
        for k, v in o.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from _numbers(v, f"{path}[{i}]")


@pytest.mark.timeout(240)
def test_bench_quick_json_and_history(tmp_path):
    out, hist = tmp_path / "bench.json", tmp_path / "history.jsonl"
    hist.write_text(json.dumps({"date": "earlier", "results": {}}) + "\n")  # kept as is
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "bench", "--quick", "--json",
                        str(out), "--history", str(hist)], capture_output=True, text=True,
                       timeout=200)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "lockstep flight" in r.stdout and "overruns per 1000" in r.stdout

    entry = json.loads(out.read_text())
    res = entry["results"]
    assert set(res) == set(bench.SECTIONS)
    assert not {k: v["failed"] for k, v in res.items() if "failed" in v}
    assert entry["mode"] == "quick" and entry["machine"]["cpus"] >= 1
    for path, v in _numbers(entry):
        assert math.isfinite(v) and v >= 0, path

    ls = res["lockstep"]
    for k in ("flight_rtf", "floor_rtf", "floor_over_flight", "floor_exchanges_per_s"):
        assert ls[k] > 0, k
    assert not ls["crashed"]
    alone = res["cycle"]["hp25_step_only"]  # no part timed: the step and the telemetry only
    assert alone["cycle"]["n"] > 0 and alone["step"]["n"] == alone["cycle"]["n"]
    assert alone["ekf"]["n"] == 0 and alone["captured_qps"] == 0
    for c in [c for c in res["cycle"].values() if not c["step_only"]]:
        for part in ("cycle", "ekf", "osqp_solve", "bare_osqp_solve", "telemetry"):
            assert c[part]["n"] > 0 and c[part]["median_ms"] > 0, part
        assert c["model_update"]["n"] > 0  # fault case 1: the Xu fault moves the model
        # and each update's parts are timed (OSQP's refactorisation in every one, the model
        # data's in those not from the cache), each within the whole update
        assert c["update_osqp"]["n"] == c["model_update"]["n"]
        for part in bench.UPDATE_PARTS:
            assert 0 < c[part]["n"] <= c["model_update"]["n"], part
            assert c[part]["median_ms"] <= c["model_update"]["max_ms"], part
        assert c["cycle_over_bare_solve"] > 0 and c["captured_qps"] > 0
        # the first-move gate (CoreConfig.adapt_move_tol, off by default): the updates made and
        # skipped, counted from the flight core's own statistics
        assert c["model_updates_per_1000"] == pytest.approx(
            1000.0 * c["model_update"]["n"] / c["cycle"]["n"])
        assert 0.0 <= c["update_skip_rate"] <= 1.0 and c["sensitivity_builds"] >= 0
        assert c["model_gate"]["n"] == 0 or c["model_gate"]["n"] >= c["model_update"]["n"]
    assert [c["hp"] for c in res["cycle"].values()] == [25, 20, 40, 25, 25, 25, 25]
    # every part of the step named once: their means per cycle add up to the step's
    pm = res["cycle"]["hp25_every_part"]["per_cycle_mean_ms"]
    assert {"jump", "monitor", "ekf", "nav_check", "mpc_solve", "step_other"} <= set(pm)
    assert math.fsum(pm.get(k, 0.0) for k in (*bench.STEP_PARTS, "step_other")) == (
        pytest.approx(pm["step"], rel=1e-9))
    assert "step_other" not in res["cycle"]["hp25"]["per_cycle_mean_ms"]
    gate = res["cycle"]["hp25_move_gate"]  # the gate on: asked, its sensitivities taken
    assert gate["model_gate"]["n"] >= gate["model_update"]["n"] and gate["sensitivity_builds"] >= 1
    assert len(res["cycle"]["hp25"]["blocks"]) == 8  # the default: move blocking ("auto")
    assert res["cycle"]["hp25_every_step_free"]["blocks"] == [1] * 25  # beside it, every step
    for key in ("hz50", "hz100", *(f"x{x}" for x in bench.SPEEDS), f"x{bench.BURN_SPEED}_burn"):
        rt = res["realtime"][key]
        assert rt["summary_read"] and rt["cycles"] > 0 and rt["overruns_per_1000"] >= 0, key
        assert set(rt["preempted_per_1000"]) == {"sitl", "autopilot"}, key
        assert rt["priority"].startswith(("SCHED_FIFO", "nice")), key  # the hint's outcome
    assert res["realtime"][f"x{bench.BURN_SPEED}_burn"]["cpu_burner"]
    # --quick's burner at idle priority: beside the suite's other worker it takes no CPU
    assert res["realtime"][f"x{bench.BURN_SPEED}_burn"]["burner_policy"] == "idle"
    ps = ls["per_step_ms"]
    assert ps["wall"] > 0 and ps["cpu_autopilot_core"] > 0 and ps["cpu_sitl"] > 0
    assert ps["preempted_sitl"] >= 0 and ps["preempted_autopilot"] >= 0
    for k in range(1, 5):
        sc = res["scenarios"][f"fault-case-{k}"]
        assert sc["rtf"] > 0 and sc["rtf_cpu"] > 0 and sc["cpu_s"] > 0
    camp = res["campaign"]
    assert camp["speedup"] > 0 and camp["same_margins"]  # the same jobs: the same margins
    assert camp["workers1"]["jobs"] == camp["workers2"]["jobs"] > 0
    g = res["growth"]
    assert set(g["by_horizon"]) == {"10", "20", "25", "40", "60"}
    assert set(g["by_parameters"]) == {"1", "2", "3", "4", "5"}
    for row in [*g["by_horizon"].values(), *g["by_parameters"].values()]:
        assert row["cycle_median_ms"] > 0 and row["bare_osqp_median_ms"] > 0

    lines = bench.read_history(hist)
    assert len(lines) == 2 and lines[0]["date"] == "earlier"
    assert lines[1]["results"] == res and lines[1]["commit"] == entry["commit"]


def test_the_cpu_burner_runs_at_idle_priority_when_asked():
    import os

    with bench.cpu_burner(idle=True) as proc:
        policy = os.sched_getscheduler(proc.pid)
        assert proc.is_alive()
    assert policy == os.SCHED_IDLE  # (the full run's burner: SCHED_OTHER, as it starts)
    assert not proc.is_alive()
