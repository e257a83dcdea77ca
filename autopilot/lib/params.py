"""Parameters: one table per process, the values it holds, and their file on disk.

Pure: no sockets, no clocks. Both processes (the plant owns SIM_ and FLT_, the autopilot MDL_,
EST_, MPC_, CTRL_, WPNAV_, FS_, MAV_) build a :class:`ParamTable` of :class:`ParamDef` and hold
the values in a :class:`ParamStore`; :mod:`.mavlink.params` speaks the MAVLink parameter protocol
on top of it.

Values and where they come from, lowest precedence first:

    default   ParamDef.default, never written to the file
    set       ParamStore.set / load_file / the parameter file: persisted
    override  ParamStore.override (command-line flags): this run only, never persisted

The file is the MAVProxy / ArduPilot ``.parm`` text format, one ``NAME VALUE`` per line, ``#``
starts a comment. Loading also accepts ``NAME,VALUE`` (Mission Planner) and QGroundControl's
``SYSID COMPID NAME VALUE TYPE`` lines.
"""

from __future__ import annotations

import contextlib
import enum
import math
import numbers
import re
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Literal, cast

from autopilot.lib.atomic import atomic_write, backup_path

NAME_MAX_LEN = 16  # MAVLink param_id is char[16], no terminator when full
_NAME_RE = re.compile(r"[A-Z][A-Z0-9_]*")
# Ints travel as float casts (see .mavlink.params): every int up to 2**24 survives float32 exactly.
INT_LIMIT = 2**24
_FLOAT32_MAX = 3.4028234663852886e38
MAX_PARAMS = 32767  # PARAM_REQUEST_READ.param_index is int16

ParamKind = Literal["float", "int"]
Value = int | float
Listener = Callable[[str, Value], None]


class ParamError(enum.IntEnum):
    """MAV_PARAM_ERROR, the codes PARAM_ERROR carries (values pinned to pymavlink by a test)."""

    NO_ERROR = 0
    DOES_NOT_EXIST = 1
    VALUE_OUT_OF_RANGE = 2
    PERMISSION_DENIED = 3
    COMPONENT_NOT_FOUND = 4
    READ_ONLY = 5


def fmt_value(x: object) -> str:
    """A number as a person writes it: 1000, 0.05, 5e6 (7 significant digits)."""
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        return repr(x)
    if isinstance(x, numbers.Integral):
        return str(int(x))
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = f"{x:.6e}" if abs(x) >= 1e6 else f"{x:.7g}"  # 5e6, not 5000000
    mantissa, e, exponent = text.partition("e")
    if not e:
        return mantissa
    if "." in mantissa:
        mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}e{int(exponent)}"


def _float32(x: float) -> float:
    """x rounded to the nearest float32, as it travels in PARAM_VALUE / PARAM_SET."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


@dataclass(frozen=True)
class ParamDef:
    """One parameter, declared once with its type, range, units and meaning.

    ``choices`` (int parameters only) names each allowed value, e.g. fault modes
    ``{0: "off", 1: "lock", 2: "hardover"}``; a value outside it is refused. ``reboot_required``
    marks parameters the owner reads only at start-up (the set is stored, but takes effect on
    the next start).
    """

    name: str
    kind: ParamKind
    default: Value
    min: Value
    max: Value
    units: str = ""
    description: str = ""
    choices: Mapping[int, str] | None = field(default=None, hash=False)
    reboot_required: bool = False

    def __post_init__(self) -> None:
        name = self.name
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise ValueError(f"{name!r}: a parameter name is uppercase A-Z, 0-9, _ "
                             "and starts with a letter")
        if len(name) > NAME_MAX_LEN:
            raise ValueError(f"{name}: longer than {NAME_MAX_LEN} characters")
        if self.kind not in ("float", "int"):
            raise ValueError(f"{name}: kind must be 'float' or 'int', not {self.kind!r}")
        for what in ("default", "min", "max"):
            v = getattr(self, what)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ValueError(f"{name}: {what} must be a finite number, not {v!r}")
            v = cast(float, v)  # a finite real (the stubs give numbers.Real no arithmetic)
            if self.kind == "int":
                if v != int(v):
                    raise ValueError(f"{name}: {what} {v!r} is not an integer")
                if abs(v) > INT_LIMIT:
                    raise ValueError(f"{name}: {what} {v!r} beyond +-2**24, "
                                     "not exact as a float cast")
                object.__setattr__(self, what, int(v))
            else:
                if abs(v) > _FLOAT32_MAX:
                    raise ValueError(f"{name}: {what} {v!r} beyond the float32 range")
                object.__setattr__(self, what, float(v))
        if not self.min <= self.default <= self.max:
            raise ValueError(f"{name}: default {fmt_value(self.default)} outside "
                             f"[{fmt_value(self.min)}, {fmt_value(self.max)}]")
        if not isinstance(self.units, str) or "\n" in self.units:
            raise ValueError(f"{name}: units must be a one-line string")
        if not isinstance(self.description, str) or not self.description.strip() \
                or "\n" in self.description:
            raise ValueError(f"{name}: description must be one non-empty line")
        if self.choices is not None:
            if self.kind != "int":
                raise ValueError(f"{name}: choices are for int parameters")
            choices = dict(self.choices)
            for k, meaning in choices.items():
                if isinstance(k, bool) or not isinstance(k, int) or not isinstance(meaning, str):
                    raise ValueError(f"{name}: choices map int -> str, got {k!r}: {meaning!r}")
                if not self.min <= k <= self.max:
                    raise ValueError(f"{name}: choice {k} outside [{self.min}, {self.max}]")
            if self.default not in choices:
                raise ValueError(f"{name}: default {self.default} is not one of the choices")
            object.__setattr__(self, "choices", MappingProxyType(choices))
        object.__setattr__(self, "reboot_required", bool(self.reboot_required))

    def range_text(self) -> str:
        """'[50, 10000] Hz'."""
        text = f"[{fmt_value(self.min)}, {fmt_value(self.max)}]"
        return f"{text} {self.units}" if self.units else text

    def choices_text(self) -> str:
        """'0=off, 1=lock, 2=hardover' ('' without choices)."""
        if not self.choices:
            return ""
        return ", ".join(f"{k}={v}" for k, v in sorted(self.choices.items()))

    def describe(self, value: Value | None = None) -> str:
        """One line for ``param show``: name, value, range, units, meaning."""
        shown = self.default if value is None else value
        text = f"{self.name} = {fmt_value(shown)} {self.range_text()}  {self.description}"
        if self.choices:
            text += f" ({self.choices_text()})"
        if self.reboot_required:
            text += " [reboot]"
        return text

    def validate(self, value: object) -> tuple[Value | None, str]:
        """(value as held, '') when acceptable, else (None, reason). Never raises.

        A float value that is out of range only because it went through float32 on the wire
        (0.3 arrives as 0.30000001) is taken as the bound itself.
        """
        name = self.name
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return None, f"{name}: {_short_repr(value)} is not a number"
        try:
            v = float(value)
        except (OverflowError, ValueError, TypeError):
            return None, f"{name}: {_short_repr(value)} is not a number"
        if not math.isfinite(v):
            return None, f"{name}: {fmt_value(v)} is not a finite number"
        if self.kind == "int":
            if isinstance(value, numbers.Integral):
                iv = int(value)
            elif v.is_integer():
                iv = int(v)
            else:
                return None, f"{name}: {fmt_value(v)} is not an integer"
            if not self.min <= iv <= self.max:
                return None, f"{name}: {fmt_value(iv)} out of range {self.range_text()}"
            if self.choices is not None and iv not in self.choices:
                return None, f"{name}: {iv} is not one of {self.choices_text()}"
            return iv, ""
        if v < self.min:
            if _float32(v) != _float32(self.min):
                return None, f"{name}: {fmt_value(v)} out of range {self.range_text()}"
            v = self.min
        elif v > self.max:
            if _float32(v) != _float32(self.max):
                return None, f"{name}: {fmt_value(v)} out of range {self.range_text()}"
            v = self.max
        return v, ""


def _short_repr(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 24 else text[:21] + "..."


def printable_name(name: object) -> str:
    """A name as it can go into a message: printable ASCII, '?' for the rest, at most 24."""
    if not isinstance(name, str):
        return _short_repr(name)
    text = "".join(c if " " <= c <= "~" else "?" for c in name)
    return text if len(text) <= 24 else text[:21] + "..."


class ParamTable:
    """The parameters of one process, in MAVLink param_index order.

    Lookup by name is case-insensitive (as ArduPilot's AP_Param::find); names held and sent are
    the declared uppercase ones.
    """

    def __init__(self, defs: Iterable[ParamDef]):
        self._defs: tuple[ParamDef, ...] = tuple(defs)
        self._index: dict[str, int] = {}
        for i, d in enumerate(self._defs):
            if not isinstance(d, ParamDef):
                raise TypeError(f"ParamTable takes ParamDef, got {type(d).__name__} at {i}")
            if d.name in self._index:
                raise ValueError(f"{d.name}: declared twice (index {self._index[d.name]} and {i})")
            self._index[d.name] = i
        if len(self._defs) > MAX_PARAMS:
            raise ValueError(f"{len(self._defs)} parameters, MAVLink indexes at most {MAX_PARAMS}")

    def __len__(self) -> int:
        return len(self._defs)

    def __iter__(self) -> Iterator[ParamDef]:
        return iter(self._defs)

    def __contains__(self, name: object) -> bool:
        return self.index_of(name) is not None

    def __getitem__(self, name: str) -> ParamDef:
        """The definition called name; KeyError if there is none."""
        i = self.index_of(name)
        if i is None:
            raise KeyError(name)
        return self._defs[i]

    def get(self, name: object) -> ParamDef | None:
        i = self.index_of(name)
        return None if i is None else self._defs[i]

    def index_of(self, name: object) -> int | None:
        """param_index of name, None if unknown (or not a string)."""
        if not isinstance(name, str):
            return None
        return self._index.get(name.upper())

    def at(self, index: int) -> ParamDef:
        """The definition at param_index; IndexError outside [0, len)."""
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(self):
            raise IndexError(f"param index {index!r} outside [0, {len(self)})")
        return self._defs[index]

    def names(self) -> list[str]:
        return [d.name for d in self._defs]


@dataclass(frozen=True)
class SetResult:
    """What a set did. ``value`` is the value now held (the old one when refused; nan for an
    unknown name); ``reason`` is '' when ok."""

    ok: bool
    value: Value
    reason: str = ""
    error: ParamError = ParamError.NO_ERROR
    reboot_required: bool = False


class ParamStore:
    """The current values of a table, persisted to ``path`` (None: memory only).

    Construction loads ``path``: a missing file gives the defaults; anything it cannot use
    (unparsable lines, unknown names, refused values, undecodable bytes) is reported in
    ``load_warnings`` and skipped. If anything was skipped the file is damaged (truncated,
    garbage, a bad edit): the parameters it does not give take their value from the last good
    copy ``<path>.bak`` (written, atomically, before every save of the file: the same text),
    if that reads back cleanly, else their default; and the file as found is kept as
    ``<path>.corrupt`` before a save can overwrite it. Every save is atomic (temp file, fsync,
    rename, fsync of the directory).

    Listeners (``subscribe``) are called as ``callback(name, value)`` after each successful
    set / override / load_file entry, after the value is held and saved; an exception from a
    listener propagates to the caller of set.
    """

    def __init__(self, table: ParamTable, path: Path | str | None = None):
        self.table = table
        self.path: Path | None = None if path is None else Path(path)
        self._values: dict[str, Value] = {d.name: d.default for d in table}
        self._saved: dict[str, Value] = {}  # explicitly set: what the file holds
        self._overridden: set[str] = set()
        self._listeners: list[Listener] = []
        self.load_warnings: list[str] = []
        if self.path is not None:
            self._load_own_file(self.path)

    # -- reading ---------------------------------------------------------------------------

    @property
    def count(self) -> int:
        return len(self.table)

    def get(self, name: str) -> Value:
        """Current value; KeyError for an unknown name."""
        return self._values[self.table[name].name]

    def __getitem__(self, name: str) -> Value:
        return self.get(name)

    def __contains__(self, name: object) -> bool:
        return name in self.table

    def items(self) -> Iterator[tuple[str, Value]]:
        """(name, current value) in param_index order."""
        return ((d.name, self._values[d.name]) for d in self.table)

    def defaults(self) -> dict[str, Value]:
        return {d.name: d.default for d in self.table}

    def source(self, name: str) -> Literal["default", "set", "override"]:
        """Where the current value of name comes from."""
        canonical = self.table[name].name
        if canonical in self._overridden:
            return "override"
        return "set" if canonical in self._saved else "default"

    def saved(self) -> dict[str, Value]:
        """The explicitly set values, the ones the file holds."""
        return dict(self._saved)

    # -- changing --------------------------------------------------------------------------

    def subscribe(self, callback: Listener) -> Callable[[], None]:
        """Call callback(name, value) after each successful change; returns an unsubscribe."""
        self._listeners.append(callback)

        def unsubscribe() -> None:
            with contextlib.suppress(ValueError):
                self._listeners.remove(callback)

        return unsubscribe

    def set(self, name: str, value: object) -> SetResult:
        """Validate, hold and persist a value. On refusal nothing changes."""
        checked = self._check(name, value)
        if isinstance(checked, SetResult):
            return checked
        pdef, new = checked
        if self.path is not None:
            try:
                self._write_params(self.path, {**self._saved, pdef.name: new})
            except OSError as exc:
                return SetResult(False, self._values[pdef.name],
                                 f"{pdef.name}: not saved: {exc.strerror or exc}",
                                 ParamError.PERMISSION_DENIED)
        self._saved[pdef.name] = new
        self._overridden.discard(pdef.name)
        self._values[pdef.name] = new
        self._notify(pdef.name, new)
        return SetResult(True, new, reboot_required=pdef.reboot_required)

    def override(self, name: str, value: object) -> SetResult:
        """Hold a value for this run only (command-line flags): validated as set, not saved.

        A later set replaces it (and is saved)."""
        checked = self._check(name, value)
        if isinstance(checked, SetResult):
            return checked
        pdef, new = checked
        self._overridden.add(pdef.name)
        self._values[pdef.name] = new
        self._notify(pdef.name, new)
        return SetResult(True, new, reboot_required=pdef.reboot_required)

    def _check(self, name: object, value: object) -> tuple[ParamDef, Value] | SetResult:
        """(the definition, the validated value), or the refusal (nothing changed)."""
        pdef = self.table.get(name)
        if pdef is None:
            return SetResult(False, math.nan, f"{printable_name(name)}: unknown parameter",
                             ParamError.DOES_NOT_EXIST)
        new, reason = pdef.validate(value)
        if new is None:
            return SetResult(False, self._values[pdef.name], reason,
                             ParamError.VALUE_OUT_OF_RANGE)
        return pdef, new

    def _notify(self, name: str, value: Value) -> None:
        for callback in list(self._listeners):
            callback(name, value)

    # -- files -----------------------------------------------------------------------------

    def load_file(self, path: Path | str) -> list[str]:
        """Set every usable entry of a parameter file (GCS ``param load``); returns warnings.

        Entries are applied as ``set`` (persisted, one write for the whole file); the rest are
        reported and skipped. If the write fails nothing changes and the failure is the last
        warning.
        """
        entries, warnings = self._parse_file(Path(path))
        if not entries:
            return warnings
        if self.path is not None:
            try:
                self._write_params(self.path, {**self._saved, **entries})
            except OSError as exc:
                return [*warnings, f"{self.path}: not saved, nothing loaded: "
                                   f"{exc.strerror or exc}"]
        for name, value in entries.items():
            self._saved[name] = value
            self._overridden.discard(name)
            self._values[name] = value
        for name, value in entries.items():
            self._notify(name, value)
        return warnings

    def save_file(self, path: Path | str) -> None:
        """Write every current value (defaults and overrides included) to path, atomically,
        in the same format (GCS ``param save``)."""
        header = "# Parameter values (all, as held at save time)\n"
        self._write_text(Path(path), header + _format_lines(self.items()))

    def _load_own_file(self, path: Path) -> None:
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            return
        except OSError as exc:
            self.load_warnings.append(f"{path}: cannot read ({exc.strerror or exc}); "
                                      "using the last good copy or the defaults")
            for name, value in self._last_good(path).items():
                self._values[name] = value
                self._saved[name] = value
            return
        entries, warnings = self._parse_bytes(raw, path)
        if not raw and backup_path(path).exists():  # we never write an empty file: cut short
            warnings = [f"{path}: empty (truncated?)"]
        self.load_warnings.extend(warnings)
        if warnings:  # damaged: what it cannot give comes from the last good copy, if any
            entries = {**self._last_good(path), **entries}
        for name, value in entries.items():
            self._values[name] = value
            self._saved[name] = value
        if warnings:
            corrupt = path.with_name(path.name + ".corrupt")
            try:
                atomic_write(corrupt, raw)
            except OSError as exc:
                self.load_warnings.append(f"{corrupt}: cannot keep a copy "
                                          f"({exc.strerror or exc})")
            else:
                self.load_warnings.append(f"{path}: copy kept as {corrupt}")

    def _last_good(self, path: Path) -> dict[str, Value]:
        """The entries of ``<path>.bak`` (the copy written before every save) if it reads back
        cleanly, reported in ``load_warnings``; {} (and why) if not."""
        bak = backup_path(path)
        try:
            raw = bak.read_bytes()
        except OSError as exc:
            why = "none" if isinstance(exc, FileNotFoundError) else exc.strerror or str(exc)
            self.load_warnings.append(f"{path}: no last good copy ({bak}: {why}); the values "
                                      "it lacks are the defaults")
            return {}
        entries, warnings = self._parse_bytes(raw, bak)
        if warnings:
            self.load_warnings.append(f"{bak}: damaged too ({warnings[0]}); the values "
                                      f"{path.name} lacks are the defaults")
            return {}
        self.load_warnings.append(f"{path}: the values it lacks are taken from the last good "
                                  f"copy {bak} ({len(entries)} set there)")
        return entries

    def _parse_file(self, path: Path) -> tuple[dict[str, Value], list[str]]:
        try:
            raw = path.read_bytes()
        except OSError as exc:
            return {}, [f"{path}: cannot read ({exc.strerror or exc})"]
        return self._parse_bytes(raw, path)

    def _parse_bytes(self, raw: bytes, where: Path) -> tuple[dict[str, Value], list[str]]:
        """Usable entries (canonical name -> validated value) and a warning per problem."""
        warnings: list[str] = []
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("utf-8", errors="replace")
            warnings.append(f"{where}: not valid UTF-8")
        entries: dict[str, Value] = {}
        lines = text.splitlines()
        for lineno, line in enumerate(lines, start=1):
            body = line.split("#", 1)[0].strip()
            if not body:
                continue
            at = f"{where}:{lineno}"
            fields = [f for f in re.split(r"[\s,]+", body) if f]
            if len(fields) == 5 and fields[0].isdigit() and fields[1].isdigit():
                fields = fields[2:4]  # QGroundControl: SYSID COMPID NAME VALUE TYPE
            if len(fields) != 2:
                warnings.append(f"{at}: expected 'NAME VALUE', got {_short_repr(body)}; skipped")
                continue
            name, text_value = fields
            pdef = self.table.get(name)
            if pdef is None:
                warnings.append(f"{at}: {printable_name(name)}: unknown parameter; skipped")
                continue
            try:
                number = float(text_value)
            except ValueError:
                warnings.append(f"{at}: {pdef.name}: {_short_repr(text_value)} is not a number; "
                                "skipped")
                continue
            if pdef.kind == "int" and re.fullmatch(r"[+-]?\d+", text_value):
                number = int(text_value)  # exact, no float rounding
            value, reason = pdef.validate(number)
            if value is None:
                warnings.append(f"{at}: {reason}; skipped")
                continue
            if pdef.name in entries:
                warnings.append(f"{at}: {pdef.name} repeated; the last value is used")
            entries[pdef.name] = value
        if raw and not raw.endswith((b"\n", b"\r")):
            warnings.append(f"{where}:{len(lines)}: no newline at the end, the file may be "
                            "truncated")
        return entries, warnings

    def _write_params(self, path: Path, values: Mapping[str, Value]) -> None:
        header = ("# Parameters set by the user; the ones not listed keep their defaults.\n"
                  "# NAME VALUE, one per line (MAVProxy / ArduPilot .parm format)\n")
        ordered = ((d.name, values[d.name]) for d in self.table if d.name in values)
        text = header + _format_lines(ordered)
        if path == self.path:  # the last good copy first: a damaged file falls back on it
            self._write_text(backup_path(path), text)
        self._write_text(path, text)

    @staticmethod
    def _write_text(path: Path, text: str) -> None:
        atomic_write(path, text.encode("utf-8"))


def _format_lines(items: Iterable[tuple[str, Value]]) -> str:
    # repr of a float is the shortest text that reads back to the same float
    return "".join(f"{name:<{NAME_MAX_LEN}} {value!r}\n" for name, value in items)
