"""``gs.param``: parameters on any component, client side (MAVSDK's Param).

The autopilot is compid 1, the plant compid 25 (reached through the autopilot's routing).
get and set retry (a refusal raises :class:`ParamRefused` with the vehicle's STATUSTEXT
reason); get_all fetches by index, re-requesting missing indices, like MAVProxy; save and
load use the MAVProxy .parm format; show describes a parameter from its component's table
(sitl.sim_params / autopilot.ap_params).

Get and set are re-sent every timeout_s (1 s) up to 10 times (MAVProxy: 3 times at 1 s,
which fails one set in 20 at 20 % loss each way; here one in 80000).
"""

from __future__ import annotations

import math
import re
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.params import ParamDef, ParamTable
from gcs_tools.gcs.errors import GcsError, LinkTimeout, ParamRefused, enum_name
from gcs_tools.gcs.ids import AUTOPILOT_COMPID, PLANT_COMPID
from sitl.sim_params import TABLE as SIM_TABLE

if TYPE_CHECKING:
    from gcs_tools.gcs.core import GroundStation, _Waiter

PARAM_RETRIES = 10


# -- the tables (descriptions for show) ---------------------------------------------------------

def param_tables() -> dict[int, ParamTable]:
    """compid -> the parameter table of that component (the ones importable here)."""
    tables: dict[int, ParamTable] = {PLANT_COMPID: SIM_TABLE}
    try:
        from autopilot.ap_params import TABLE as AP_TABLE
    except Exception:  # not written yet, or broken: the descriptions are optional
        pass
    else:
        tables[AUTOPILOT_COMPID] = AP_TABLE
    return tables


def find_param_def(name: str, component: int | None = None) -> tuple[int, ParamDef] | None:
    """(compid, definition) of a parameter, looked up in that component's table (or any)."""
    tables = param_tables()
    order = [component] if component in tables else []
    order += [c for c in tables if c not in order]
    for comp in order:
        d = tables[comp].get(name)
        if d is not None:
            return comp, d
    return None


def default_component(name: str) -> int:
    """The component that owns a parameter by its prefix: SIM_/FLT_ the plant, else 1."""
    return PLANT_COMPID if name.upper().startswith(("SIM_", "FLT_")) else AUTOPILOT_COMPID


def _f32(x: float) -> float:
    try:
        return struct.unpack("<f", struct.pack("<f", float(x)))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def _same_value(sent: float, echoed: float) -> bool:
    a, b = _f32(sent), _f32(echoed)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b or abs(a - b) <= 1e-6 * max(1.0, abs(a))


# -- .parm files ----------------------------------------------------------------------------

def _parm_value(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 2**24 else repr(float(v))


def read_parm(path: str | Path) -> list[tuple[str, float]]:
    """(NAME, value) entries of a .parm file (MAVProxy NAME VALUE, Mission Planner NAME,VALUE,
    QGC SYSID COMPID NAME VALUE TYPE; # comments). ValueError naming the line otherwise."""
    out = []
    for lineno, line in enumerate(Path(path).read_text().splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        fields = [f for f in re.split(r"[\s,]+", body) if f]
        if len(fields) == 5 and fields[0].isdigit() and fields[1].isdigit():
            fields = fields[2:4]
        if len(fields) != 2:
            raise ValueError(f"{path}:{lineno}: expected 'NAME VALUE', got {body!r}")
        try:
            out.append((fields[0].upper(), float(fields[1])))
        except ValueError:
            raise ValueError(f"{path}:{lineno}: {fields[1]!r} is not a number") from None
    return out


# -- the namespace ------------------------------------------------------------------------------

class Param:
    """Parameters of the vehicle's components (``gs.param``)."""

    def __init__(self, gs: GroundStation) -> None:
        self._gs = gs

    def get(self, name: str, component: int = AUTOPILOT_COMPID, retries: int = PARAM_RETRIES,
            timeout_s: float | None = None) -> float:
        """PARAM_REQUEST_READ by name; the value (float cast). KeyError if it does not exist."""
        gs = self._gs
        timeout_s = timeout_s or gs.timeout_s
        name = name.upper()
        src = gs._from(component)
        with gs._expect(["PARAM_VALUE", "PARAM_ERROR"],
                        lambda m: src(m) and m.param_id == name) as w:
            for attempt in range(retries + 1):
                if attempt:
                    gs.resends["PARAM_REQUEST_READ"] += 1
                gs.send("param_request_read", gs.target_system, component, name.encode(), -1)
                m = w.get(timeout_s)
                if m is None:
                    continue
                if m.get_type() == "PARAM_ERROR":
                    raise KeyError(f"{name}: {enum_name('MAV_PARAM_ERROR', m.error)} "
                                   f"on component {component}")
                return float(m.param_value)
        raise LinkTimeout(f"{name}: no PARAM_VALUE from component {component} "
                          f"after {retries + 1} requests")

    def set(self, name: str, value: float, component: int = AUTOPILOT_COMPID,
            retries: int = PARAM_RETRIES, timeout_s: float | None = None) -> float:
        """PARAM_SET and wait for the PARAM_VALUE echo; returns the value now held.

        Re-sent on timeout (up to retries times). Raises :class:`ParamRefused` (with the
        vehicle's STATUSTEXT reason) when PARAM_ERROR arrives or the echoed value differs.
        """
        gs = self._gs
        timeout_s = timeout_s or gs.timeout_s
        name = name.upper()
        value = float(value)
        src = gs._from(component)
        ptype = mavlink.MAV_PARAM_TYPE_REAL32
        found = find_param_def(name, component)
        if found is not None and found[1].kind == "int":
            ptype = mavlink.MAV_PARAM_TYPE_INT32  # the value still travels as a float cast
        started = time.monotonic()
        with gs._expect(["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"], src) as w:
            for attempt in range(retries + 1):
                if attempt:
                    gs.resends["PARAM_SET"] += 1
                gs.send("param_set", gs.target_system, component, name.encode(), value, ptype)
                deadline = time.monotonic() + timeout_s
                held = None
                while (m := w.get(deadline - time.monotonic())) is not None:
                    t = m.get_type()
                    if t == "STATUSTEXT" or m.param_id != name:
                        continue
                    if t == "PARAM_ERROR":
                        raise ParamRefused(name, value, held,
                                           self._refusal_reason(w, started, component, name,
                                                                enum_name("MAV_PARAM_ERROR",
                                                                          m.error)))
                    held = float(m.param_value)
                    if _same_value(value, held):
                        return held
                    raise ParamRefused(name, value, held,
                                       self._refusal_reason(w, started, component, name,
                                                            "value not taken"))
        raise LinkTimeout(f"{name}: no PARAM_VALUE from component {component} after "
                          f"{retries + 1} PARAM_SET")

    def _refusal_reason(self, w: _Waiter, started: float, component: int, name: str,
                        fallback: str, wait_s: float = 0.5) -> str:
        """The STATUSTEXT explaining a refusal (it follows PARAM_VALUE / PARAM_ERROR)."""
        def mentions(text: str) -> bool:
            return name in text.upper()

        deadline = time.monotonic() + wait_s
        while True:
            texts = [t for t in self._gs.statustexts_since(started, component) if mentions(t)]
            if texts:
                return " ".join(texts)
            m = w.get(deadline - time.monotonic())
            if m is None:
                return fallback
            if m.get_type() == "STATUSTEXT" and mentions(m.text):
                return m.text

    def get_all(self, component: int = AUTOPILOT_COMPID, timeout_s: float = 10.0,
                progress: Callable[[int, int], None] | None = None) -> dict[str, float]:
        """Every parameter of a component, in index order (MAVProxy's fetch): the list is
        requested, indices that did not arrive are re-requested by index until complete."""
        gs = self._gs
        src = gs._from(component)
        got: dict[int, tuple[str, float]] = {}
        count: int | None = None
        gap_s = max(0.3, gs.timeout_s)
        deadline = time.monotonic() + timeout_s
        with gs._expect(["PARAM_VALUE"], src) as w:
            gs.send("param_request_list", gs.target_system, component)
            last_rx = time.monotonic()
            while count is None or len(got) < count:
                now = time.monotonic()
                if now > deadline:
                    have = "nothing" if count is None else f"{len(got)} of {count}"
                    raise LinkTimeout(f"param list of component {component}: {have} "
                                      f"after {timeout_s:g} s")
                m = w.get(min(deadline - now, 0.1))
                if m is not None:
                    last_rx = time.monotonic()
                    if m.param_count > 0 and 0 <= m.param_index < m.param_count:
                        count = m.param_count
                        if m.param_index not in got and progress is not None:
                            progress(len(got) + 1, count)
                        got[m.param_index] = (m.param_id, float(m.param_value))
                    continue
                if time.monotonic() - last_rx < gap_s:
                    continue
                last_rx = time.monotonic()
                if count is None:
                    gs.send("param_request_list", gs.target_system, component)
                    continue
                missing = [i for i in range(count) if i not in got]
                for i in missing[:32]:  # a burst at a time, like MAVProxy
                    gs.send("param_request_read", gs.target_system, component, b"", i)
        return {got[i][0]: got[i][1] for i in sorted(got)}

    def save(self, path: str | Path, component: int = AUTOPILOT_COMPID) -> int:
        """Fetch every parameter and write them as a MAVProxy .parm file; returns the count."""
        values = self.get_all(component)
        lines = [f"# parameters of system {self._gs.target_system} component {component}\n"]
        lines += [f"{name:<16} {_parm_value(v)}\n" for name, v in values.items()]
        Path(path).write_text("".join(lines))
        return len(values)

    def load(self, path: str | Path, component: int = AUTOPILOT_COMPID,
             ) -> tuple[int, list[str]]:
        """Set every parameter of a .parm file whose value differs from the vehicle's.

        Returns (number set, problems): refused values and unknown names are reported, the
        rest still set. The file is parsed as lib.params reads it (NAME VALUE, NAME,VALUE or
        QGC's 5 columns; # comments).
        """
        entries = read_parm(path)
        current = self.get_all(component)
        done, problems = 0, []
        for name, value in entries:
            if name not in current:
                problems.append(f"{name}: unknown on component {component}")
                continue
            if _same_value(value, current[name]):
                continue
            try:
                self.set(name, value, component)
                done += 1
            except GcsError as exc:
                problems.append(str(exc))
        return done, problems

    def show(self, name: str, component: int | None = None, fetch: bool = False,
             echo: bool = True) -> str:
        """Print (echo) and return the description line of a parameter: value, range, units,
        meaning, from the component's table (sitl.sim_params / autopilot.ap_params). The value
        shown is the default, or the vehicle's current one with fetch=True."""
        found = find_param_def(name, component)
        if found is None:
            known = ", ".join(f"{c}" for c in param_tables())
            line = f"{name.upper()}: no description (tables known for components {known})"
        else:
            comp, pdef = found
            value = self.get(pdef.name, comp) if fetch else None
            line = f"[component {comp}] {pdef.describe(value)}"
        if echo:
            print(line)
        return line
