"""Shared fixtures (real processes on loopback, always stopped) and the test groups.

Every test is in exactly one group, registered in pyproject.toml (``--strict-markers``):

    unit     the pure cores: no process started, no flight through FlightCore
    inproc   flights in this process: the plant and FlightCore (or the whole Vehicle) stepped
             together, e.g. gcs_tools.scenario.run_inproc
    stack    starts heli-sitl / heli-autopilot / heli-gcs processes (the fixtures below,
             gcs_tools.procs, scenario.run_mavlink or run_fleet, or the programs themselves
             by subprocess)
    interop  real third-party clients (MAVProxy, MAVSDK) against the stack
    report   the report's experiments (anything of gcs_tools.report)

A group mark on the test, its class or its module (``pytestmark``) decides. Without one the
group comes from what the test's code names (see `_RULES`): the test function, the fixtures it
uses (defined in tests/), and the tests' own helpers those call, followed transitively; nothing
named gives ``unit``. A run-time guard keeps the rule honest: a ``unit`` or ``inproc`` test that
starts one of the project's programs or a third-party client fails, and so does a ``unit`` test
that steps FlightCore, each with the group it should have.

    python3 -m pytest -q -m unit                  # a developer's loop: the pure cores
    python3 -m pytest -q -m "unit or inproc"      # plus the in-process flights
    python3 -m pytest -q                          # everything (CI)
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import contextlib
import functools
import inspect
import json
import shlex
import subprocess
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from gcs_tools.plant_link import PlantLink
from gcs_tools.procs import IDLE_PACE, start_sitl


@pytest.fixture
def sitl(tmp_path):
    """Factory: start ``heli-sitl --lockstep`` (port chosen by the OS) and connect a PlantLink.

    Every process and link started through it is stopped at teardown, pass or fail.
    """
    stack = contextlib.ExitStack()

    def start(*args: str, params: dict | None = None, name: str = "sitl", lockstep=True):
        pfile = tmp_path / f"{name}.parm"
        if params:
            pfile.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
        argv = (["--lockstep"] if lockstep else []) + list(args)
        proc, port = start_sitl(*argv, params=pfile)
        stack.callback(proc.stop)
        link = PlantLink(port)
        stack.callback(link.close)
        return proc, port, link

    with stack:
        yield start


@pytest.fixture
def stack(tmp_path):
    """Factory: heli-sitl + heli-autopilot (both lockstep) + a GroundStation, on free ports.

    Returns a Stack with .gcs (GroundStation), .sitl / .autopilot (Proc), .start_autopilot()
    and .start_sitl() to (re)start either process with the same files. All stopped at teardown.
    """
    import re
    import sys

    from gcs_tools.gcs import GroundStation
    from gcs_tools.procs import Proc

    stack = contextlib.ExitStack()

    class Stack:
        def __init__(self):
            self.gcs = GroundStation("udpin:127.0.0.1:0")
            stack.callback(self.gcs.close)
            self.gcs_port = self.gcs.conn.port.getsockname()[1]
            self.sitl = self.autopilot = None
            self.sitl_port = None
            self.speed: float | None = None  # None: lockstep; else real time at this factor

        def start_sitl(self, *args, params: dict | None = None):
            pfile = tmp_path / "sitl.parm"
            if params:
                pfile.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
            port_args = () if self.sitl_port is None else ("--port", str(self.sitl_port))
            mode = ["--lockstep"] if self.speed is None else ["--speed", str(self.speed)]
            argv = [sys.executable, "-m", "sitl.cli", *mode, "--rerun", "off",
                    "--params", str(pfile),
                    *port_args, *args]
            if self.sitl_port is None:
                argv += ["--port", "0"]
            self.sitl = Proc(argv)
            stack.callback(self.sitl.stop)
            m = self.sitl.wait_for_line(re.compile(r"listening on [\d.]+:(\d+)"))
            self.sitl_port = int(m.group(1))
            return self.sitl

        def start_autopilot(self, *args, params: dict | None = None):
            pfile = tmp_path / "ap.parm"
            if params:
                pfile.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
            mode = ["--lockstep", *IDLE_PACE] if self.speed is None else []
            self.autopilot = Proc([sys.executable, "-m", "autopilot.cli", *mode, "--rerun", "off",
                                   "--plant", f"127.0.0.1:{self.sitl_port}",
                                   "--gcs", f"udpout:127.0.0.1:{self.gcs_port}",
                                   "--params", str(pfile), *args])
            stack.callback(self.autopilot.stop)
            self.autopilot.wait_for_line(re.compile("ready"))
            self.gcs.wait_vehicle(timeout_s=20)
            self.wait_ready()
            return self.autopilot

        def wait_ready(self):
            """Wait on health before arming (as MAVSDK does): the navigation solution flows
            and the AHRS health bit is set."""
            ahrs = 1 << 21  # MAV_SYS_STATUS_AHRS
            self.gcs.wait_message("SYS_STATUS", lambda m: m.onboard_control_sensors_health & ahrs,
                                  timeout_s=30, component=1)

    def start(sitl_params: dict | None = None, ap_params: dict | None = None,
              speed: float | None = None) -> Stack:
        s = Stack()
        s.speed = speed
        s.start_sitl(params=sitl_params)
        s.start_autopilot(params=ap_params)
        return s

    with stack:
        yield start


@pytest.fixture(scope="session")
def quick_flights(tmp_path_factory):
    """The report's flight experiments (``gcs_tools.report.flights.run``, --quick), flown once a
    session: the out dir, the Section and the fixed flights' metrics by experiment (a
    ``Flown``). Its fixed flights are the shipped scenarios as ``heli-gcs scenario run`` flies
    them (nominal, stability 1-3, fault case 3), so tests/test_scenarios.py checks those flights
    here rather than flying them a second time. Its users are in xdist group "report-flights"
    (one worker flies it) with a timeout for it (about 2 minutes on two idle cores)."""
    from gcs_tools.report import flights
    from gcs_tools.report.flights.experiments import sort_results
    from gcs_tools.report.flights.section import load_raw

    out = tmp_path_factory.mktemp("report_flights")
    s = flights.run(out, quick=True, workers=2, progress=None)
    flown = sort_results(flights.plan(True), load_raw(out / "flights_raw.pkl").flights)
    return out, s, flown


# -- test groups -------------------------------------------------------------------------------

GROUPS = ("unit", "inproc", "stack", "interop", "report")
TESTS = Path(__file__).resolve().parent

# (group, modules, names, strings), first match wins. A test's code names a module when it
# imports it (or a name from it); a name is any global or attribute it uses; a string is a
# literal, e.g. an argv element.
_RULES: tuple[tuple[str, tuple[str, ...], frozenset[str], frozenset[str]], ...] = (
    ("interop", ("mavsdk", "MAVProxy"), frozenset(), frozenset({"MAVProxy.mavproxy"})),
    ("report", ("gcs_tools.report",), frozenset(), frozenset()),
    ("stack", ("gcs_tools.procs",), frozenset({"run_mavlink", "run_fleet"}),
     frozenset({"sitl.cli", "autopilot.cli", "gcs_tools.cli",
                "heli-sitl", "heli-autopilot", "heli-gcs"})),
    ("inproc", (), frozenset({"run_inproc", "FlightCore", "Vehicle"}), frozenset()),
)
# argv elements of a process only a stack (or interop) test may start
_PROGRAMS = frozenset({"sitl.cli", "autopilot.cli", "gcs_tools.cli", "MAVProxy.mavproxy",
                       "heli-sitl", "heli-autopilot", "heli-gcs", "mavproxy.py"})


class _Refs:
    """What some code names: modules, names, string literals."""

    def __init__(self) -> None:
        self.modules: set[str] = set()
        self.names: set[str] = set()
        self.strings: set[str] = set()
        self._seen: set[int] = set()

    def add(self, obj: object) -> None:
        """Add a function's or a class's code, and that of the tests' helpers it uses."""
        obj = inspect.unwrap(obj) if callable(obj) else obj
        if id(obj) in self._seen:
            return
        self._seen.add(id(obj))
        if isinstance(obj, type):
            for v in vars(obj).values():
                if isinstance(v, staticmethod | classmethod):
                    v = v.__func__
                if isinstance(v, types.FunctionType | property):
                    self.add(v.fget if isinstance(v, property) else v)
            return
        code = getattr(obj, "__code__", None)
        if code is not None:
            self._code(code, getattr(obj, "__globals__", {}))

    def _code(self, code: types.CodeType, glob: dict) -> None:
        for name in code.co_names:
            self.names.add(name)
            self.modules.add(name)  # the dotted names of import statements
            if name in glob:
                v = glob[name]
                v = inspect.unwrap(v) if isinstance(v, types.FunctionType) else v
                mod = v.__name__ if isinstance(v, types.ModuleType) else \
                    getattr(v, "__module__", None)
                if isinstance(mod, str):
                    self.modules.add(mod)
                if _in_tests(v):
                    self.add(v)
        for c in code.co_consts:
            if isinstance(c, types.CodeType):
                self._code(c, glob)
            elif isinstance(c, str):
                self.strings.add(c)
            elif isinstance(c, tuple | frozenset):
                self.strings.update(x for x in c if isinstance(x, str))


def _in_tests(obj: object) -> bool:
    """A function or class defined in this folder (a test helper, to be followed)."""
    if not isinstance(obj, type | types.FunctionType):
        return False
    try:
        path = inspect.getsourcefile(obj)
    except TypeError:
        return False
    return path is not None and Path(path).resolve().is_relative_to(TESTS)


def rule_group(item: pytest.Item) -> str:
    """The group `_RULES` give a test (its explicit marks aside)."""
    refs = _Refs()
    refs.add(getattr(item, "obj", None))
    info = getattr(item, "_fixtureinfo", None)
    for defs in (info.name2fixturedefs.values() if info else ()):
        func = defs[-1].func
        if _in_tests(inspect.unwrap(func)):
            refs.add(func)
    for group, modules, names, strings in _RULES:
        if any(m == p or m.startswith(p + ".") for m in refs.modules for p in modules) \
                or refs.names & names or refs.strings & strings:
            return group
    return "unit"


def group_of(item: pytest.Item) -> str:
    """The group of a collected test (its mark, or the one the rule gave it)."""
    marks = {m.name for m in item.iter_markers() if m.name in GROUPS}
    assert len(marks) == 1, (item.nodeid, marks)
    return marks.pop()


@pytest.hookimpl(tryfirst=True)  # before -m deselects by these marks
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        marks = {m.name for m in item.iter_markers() if m.name in GROUPS}
        if len(marks) > 1:
            raise pytest.UsageError(f"{item.nodeid} is marked {' and '.join(sorted(marks))}: "
                                    f"a test is in one group of {', '.join(GROUPS)}")
        if not marks:
            item.add_marker(rule_group(item))


# -- the order of the run ------------------------------------------------------------------------
#
# xdist (--dist loadgroup, --no-loadscope-reorder) hands the work out in collection order, one
# unit at a time to whichever worker runs short: a test, or a whole xdist_group. The longest
# blocks go first (longest-processing-time first), so that the two workers finish together
# rather than one idling while the other flies the last long flight; a block is an xdist group,
# else a module (kept together: a module fixture is set up once per worker, not per test). The
# costs are tests/durations.json (seconds per test id, a quiet run's setup + call + teardown):
# `python3 -m pytest --store-durations` updates it from the run it finishes.

DURATIONS = TESTS / "durations.json"
# a test not in the file: a guess by its group (the slow ones are in the file)
_DEFAULT_S = {"unit": 0.05, "inproc": 5.0, "stack": 5.0, "interop": 10.0, "report": 10.0}


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--store-durations", action="store_true", default=False,
                     help=f"write each test's duration (setup + call + teardown, s) to "
                          f"{DURATIONS.relative_to(TESTS.parent)}: the order of later runs")


def _block(item: pytest.Item) -> str:
    """What is scheduled together: the test's xdist group, else its module."""
    mark = item.get_closest_marker("xdist_group")
    if mark is not None:
        return "group:" + str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
    return "module:" + item.nodeid.split("::", 1)[0]


def schedule_order(items: list[pytest.Item], costs: dict[str, float]) -> list[pytest.Item]:
    """The items, their blocks longest first (ties: as collected), each block as collected."""
    first: dict[str, int] = {}
    total: dict[str, float] = {}
    for i, item in enumerate(items):
        b = _block(item)
        first.setdefault(b, i)
        total[b] = total.get(b, 0.0) + costs.get(item.nodeid, _DEFAULT_S[group_of(item)])
    return sorted(items, key=lambda it: (-total[_block(it)], first[_block(it)]))


class _Schedule:
    """The order (above) and --store-durations, registered as a plugin by pytest_configure (its
    collection hook runs after the one that gives the groups)."""

    def __init__(self, store: bool) -> None:
        self.store = store
        self.durations: dict[str, float] = {}

    @pytest.hookimpl(trylast=True)
    def pytest_collection_modifyitems(self, items: list[pytest.Item]) -> None:
        costs = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
        items[:] = schedule_order(items, costs)

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        self.durations[report.nodeid] = self.durations.get(report.nodeid, 0.0) + report.duration

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        if self.store and not hasattr(session.config, "workerinput"):  # the controller
            old = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
            new = {**old, **{k: round(v, 2) for k, v in self.durations.items()}}  # a part run
            new = {k: v for k, v in new.items() if _still_defined(k)}
            DURATIONS.write_text(json.dumps(dict(sorted(new.items())), indent=0) + "\n")


def _still_defined(nodeid: str) -> bool:
    """A test id whose module still defines its function (a renamed or removed test's cost
    would go on weighing on its block's place in the order)."""
    path, _, rest = nodeid.partition("::")
    name = rest.split("::")[-1].split("[", 1)[0]
    return f"def {name}(" in _source(path)


@functools.cache
def _source(path: str) -> str:
    f = TESTS.parent / path
    return f.read_text() if f.is_file() else ""


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(_Schedule(config.getoption("store_durations")),
                                  "heli-schedule")


# -n auto: one and a half workers a CPU (3 on 2 cores), not one. The stack tests wait on the
# wall clock for much of their time (real-time flights, refusals answered by silence, 1 Hz
# heartbeats, process start-ups): on a loaded 2-core machine test_signing took 42 wall s for
# 10 CPU s (its processes included), test_lossy 59 for 21, the quick bench 78 for 24, and with a
# worker a core those waits left a core idle. Lockstep flights run in simulation time, so a
# third worker slows them without changing them; the real-time tests stay in one xdist group.
def workers_for(cpus: int) -> int:
    """xdist workers for -n auto on a machine with this many usable CPUs."""
    return max(1, cpus + cpus // 2)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    import os

    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return workers_for(cpus)


def _argv(args: Any) -> list[str]:
    """Popen's args as a list of strings (a command line is split as the shell would)."""
    if isinstance(args, str | bytes):
        return shlex.split(args if isinstance(args, str) else args.decode())
    try:
        return [str(a) for a in args]
    except TypeError:  # one path-like
        return [str(args)]


@contextlib.contextmanager
def _guard(item: pytest.Item) -> Iterator[None]:
    """Fail a test that does what its group says it does not."""
    group = group_of(item)
    undo: list[Callable[[], None]] = []
    if group in ("unit", "inproc"):
        real_init = subprocess.Popen.__init__

        def init(self, args, *a, **kw):
            argv = _argv(args)
            if any(x in _PROGRAMS or Path(x).name in _PROGRAMS for x in argv):
                self.args, self.returncode = args, None  # (for its repr in the report)
                raise RuntimeError(f"{item.nodeid} is grouped {group!r} but starts "
                                   f"{shlex.join(argv)}: mark it pytest.mark.stack (or interop)")
            real_init(self, args, *a, **kw)

        subprocess.Popen.__init__ = init
        undo.append(lambda: setattr(subprocess.Popen, "__init__", real_init))
    if group == "unit":
        from autopilot.core import FlightCore

        real_step = FlightCore.step

        def step(self, *a, **kw):
            raise RuntimeError(f"{item.nodeid} is grouped 'unit' but flies FlightCore: "
                               "mark it pytest.mark.inproc")

        FlightCore.step = step
        undo.append(lambda: setattr(FlightCore, "step", real_step))
    try:
        yield
    finally:
        for u in reversed(undo):
            u()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item):
    with _guard(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item):
    with _guard(item):
        return (yield)
