"""The test groups of tests/conftest.py: the rule's verdict on each shape of test a group is for,
every collected test in exactly one group, and the run-time guard.

The shapes are the helpers below (not tests: they never run). The tests here name them only by
string, so that the rule does not follow them into these tests' own group (which is unit).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import subprocess
import sys
from types import SimpleNamespace

import conftest  # tests/conftest.py (tests/ is on sys.path)
import pytest

from gcs_tools import scenario
from gcs_tools.procs import Proc, start_sitl

# -- the shapes ----------------------------------------------------------------------------------


def _pure():
    from autopilot.lib.frames import wrap_pi

    return wrap_pi(4.0)


def _bare_interpreter():  # as test_layering: a fresh interpreter is not a stack
    subprocess.run([sys.executable, "-c", "import autopilot"], check=True)


def _plant_fixture(tmp_path):  # as test_gcs's module fixture
    proc, port = start_sitl("--lockstep", params=tmp_path / "sitl.parm")
    yield port
    proc.stop()


def _help():
    subprocess.run([sys.executable, "-m", "sitl.cli", "--help"], check=True)


def _through_a_helper():
    _help()


@contextlib.contextmanager
def _own_stack():  # as test_lossy's lossy_stack
    p = Proc([sys.executable, "-m", "autopilot.cli"])
    yield p
    p.stop()


def _through_a_context_manager():
    with _own_stack():
        pass


def _flies_in_process():
    return scenario.run_inproc(scenario.load("nominal"))


def _flies_over_mavlink():
    return scenario.run_mavlink(scenario.load("nominal"))


def _vehicle_in_process():
    from autopilot.vehicle import Vehicle

    return Vehicle


def _mavsdk():
    from mavsdk.asyncio import Mavsdk

    return Mavsdk


def _mavproxy():
    subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", "--master=udpin:0.0.0.0:0"])


def _report():
    from gcs_tools.report import flights

    return flights.Bisection


def _item(test: str, **fixtures: str):
    """A collected test as the rule sees it: its function and its fixtures' functions."""
    defs = {name: [SimpleNamespace(func=globals()[f])] for name, f in fixtures.items()}
    return SimpleNamespace(obj=globals()[test], _fixtureinfo=SimpleNamespace(name2fixturedefs=defs))


@pytest.mark.parametrize(("test", "fixtures", "group"), [
    ("_pure", {}, "unit"),
    ("_bare_interpreter", {}, "unit"),
    ("_pure", {"plant": "_plant_fixture"}, "stack"),
    ("_help", {}, "stack"),
    ("_through_a_helper", {}, "stack"),
    ("_through_a_context_manager", {}, "stack"),
    ("_flies_in_process", {}, "inproc"),
    ("_vehicle_in_process", {}, "inproc"),
    ("_flies_over_mavlink", {}, "stack"),
    ("_mavsdk", {}, "interop"),
    ("_mavproxy", {}, "interop"),
    ("_report", {}, "report"),
])
def test_the_rule_groups_each_shape(test, fixtures, group):
    assert conftest.rule_group(_item(test, **fixtures)) == group


def test_every_collected_test_is_in_one_group_and_the_process_fixtures_make_a_stack(request):
    items = request.session.items
    assert items
    for item in items:
        marks = [m.name for m in item.iter_markers() if m.name in conftest.GROUPS]
        assert len(marks) == 1, (item.nodeid, marks)
        if {"sitl", "stack"} & set(getattr(item, "fixturenames", ())):
            assert marks[0] in ("stack", "interop"), item.nodeid


def test_the_guard_refuses_a_program_and_a_flight_in_a_unit_test():
    # spelled (at run time: the compiler folds "a" + "b") so that the rule does not see them
    with pytest.raises(RuntimeError, match="mark it pytest.mark.stack"):
        subprocess.Popen([sys.executable, "-m", ".".join(["sitl", "cli"]), "--help"])
    core = importlib.import_module("autopilot.core")
    with pytest.raises(RuntimeError, match="mark it pytest.mark.inproc"):
        getattr(core, "".join(["Flight", "Core"])).step(None, None, None)


def test_the_run_takes_the_longest_blocks_first_each_in_one_piece(request):
    """The collection order xdist hands out (conftest.schedule_order): each block (an xdist
    group, else a module) in one piece, the blocks by their cost in tests/durations.json."""
    # (the options are the cache plugin's: absent, False, under -p no:cacheprovider)
    if request.config.getoption("failedfirst", False) or request.config.getoption("newfirst",
                                                                                  False):
        pytest.skip("--ff / --nf put their own tests first")
    items = request.session.items
    costs = json.loads(conftest.DURATIONS.read_text())
    order: list[str] = []
    total: dict[str, float] = {}
    for item in items:
        b = conftest._block(item)
        if not order or order[-1] != b:
            assert b not in order, f"{b} is split: {item.nodeid}"
            order.append(b)
        total[b] = total.get(b, 0.0) + costs.get(item.nodeid,
                                                 conftest._DEFAULT_S[conftest.group_of(item)])
    totals = [total[b] for b in order]
    assert totals == sorted(totals, reverse=True), list(zip(order, totals, strict=True))
