"""Mission files on the vehicle: QGC WPL 110 (.waypoints), read and written with mavwp.

Pure file format, no protocol. Two layers:

- :func:`load_waypoints` / :func:`save_waypoints`: the .waypoints format as ground stations write
  it (QGC WPL 100 and 110 read by ``mavwp.MAVWPLoader``; written as QGC WPL 110, tab separated:
  seq current frame command p1 p2 p3 p4 lat lon alt autocontinue). Latitude and longitude are
  printed with 8 decimals, as Mission Planner does: mavwp's own ``save`` prints 6 (0.11 m), which
  would not survive a round trip of MISSION_ITEM_INT's 1e-7 degrees. :mod:`gcs_tools.mission_files`
  uses these (the autopilot never imports gcs_tools).
- :class:`MissionStore`: the vehicle's own mission file. ``save`` replaces the file atomically
  (a crash leaves the old mission or the new one, never half of one); ``load`` is strict, because
  a file the vehicle wrote itself that does not read back cleanly is damaged: anything mavwp
  refuses, a file not ending in a newline (truncated), seq numbers not 0, 1, 2, ... A damaged
  file is moved aside to ``<path>.corrupt`` and reported; the last good copy ``<path>.bak``
  (written before every save, the same text) is restored and used if it reads back cleanly,
  else the vehicle starts empty.

Item 0 is home (ArduPilot's convention, see :mod:`autopilot.mission`). A mission uploaded with
PX4's numbering (its seq 0 a real item, no home on the wire) is stored the same way, home first,
with the comment line ``# numbering: px4`` after the header (mavwp and ground stations skip
``#`` lines), so that the reload gives it back in the numbering it was accepted in: without it, a
restart read the uploaded seq 0 as home and the mission came back one item longer. Fence and
rally lists (:mod:`autopilot.fence`) are stored in the same layout, seq from 0, no home.

Numbers are written so that MISSION_ITEM_INT's float32 values read back the same (``%f`` where
that is exact, as Mission Planner writes them, else nine significant digits).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pymavlink import mavwp
from pymavlink.dialects.v20 import common as mavlink

from autopilot.lib.atomic import atomic_write, backup_path
from autopilot.lib.geodesy import deg_to_e7
from autopilot.mission import MissionItem

WPL_HEADER = "QGC WPL 110"
_HEADERS = ("QGC WPL 100", "QGC WPL 110")  # what mavwp.MAVWPLoader.load reads as text
CORRUPT_SUFFIX = ".corrupt"
PX4_NUMBERING = "# numbering: px4"  # the line that marks a mission uploaded PX4-style


def _num(v: float) -> str:
    """A float32 field as text that reads back as the same float32."""
    text = f"{v:f}"
    if not math.isfinite(v) or np.float32(float(text)) == np.float32(v):
        return text
    return f"{v:.9g}"


class PreciseWPLoader(mavwp.MAVWPLoader):
    """mavwp's loader, writing latitude and longitude to 1e-8 degrees (mavwp: 1e-6) and the
    other numbers so that a float32 reads back the same (mavwp: 6 decimals)."""

    comment_lines: tuple[str, ...] = ()  # written after the header

    def text(self) -> str:
        """The QGC WPL 110 file contents."""
        out = io.StringIO()
        out.write(WPL_HEADER + "\n")
        for line in self.comment_lines:
            out.write(line + "\n")
        for w in self.wpoints:
            cols = [f"{w.seq:d}", f"{w.current:d}", f"{w.frame:d}", f"{w.command:d}",
                    _num(w.param1), _num(w.param2), _num(w.param3), _num(w.param4),
                    f"{w.x:.8f}", f"{w.y:.8f}", _num(w.z), f"{w.autocontinue:d}"]
            out.write("\t".join(cols) + "\n")
        return out.getvalue()

    def save(self, filename):
        atomic_write(Path(filename), self.text().encode("ascii"))


def load_waypoints(path) -> list[MissionItem]:
    """Read a .waypoints file (QGC WPL 100 or 110) with mavwp; item i gets seq i.

    Raises what mavwp raises for a file it cannot read (``mavwp.MAVWPError``, ``ValueError``,
    ``OSError``, ``UnicodeDecodeError``).
    """
    wp = mavwp.MAVWPLoader()
    wp.load(str(path))
    return [
        MissionItem(
            seq=i, frame=int(w.frame), command=int(w.command), current=int(w.current),
            autocontinue=int(w.autocontinue), param1=float(w.param1), param2=float(w.param2),
            param3=float(w.param3), param4=float(w.param4), x=deg_to_e7(w.x), y=deg_to_e7(w.y),
            z=float(w.z),
        )
        for i, w in enumerate(wp.wpoints)
    ]


def waypoints_text(items: Sequence[MissionItem], px4_numbering: bool = False) -> str:
    """Items as the QGC WPL 110 text :func:`save_waypoints` writes (with ``px4_numbering``, the
    line saying the mission was uploaded PX4-style)."""
    wp = PreciseWPLoader()
    wp.comment_lines = (PX4_NUMBERING,) if px4_numbering else ()
    for it in items:
        wp.add(mavlink.MAVLink_mission_item_message(
            0, 0, it.seq, it.frame, it.command, it.current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z))
    return wp.text()


def save_waypoints(path, items: Sequence[MissionItem]) -> None:
    """Write items as a QGC WPL 110 file, atomically (temp file, fsync, rename)."""
    atomic_write(Path(path), waypoints_text(items).encode("ascii"))


def _check_layout(text: str) -> list[str]:
    """Why a file the vehicle wrote does not read back cleanly ([] if it does)."""
    if not text:
        return ["empty file (truncated?)"]
    if not text.endswith("\n"):
        return ["no newline at the end: truncated"]
    lines = text.splitlines()
    if lines[0].strip() not in _HEADERS:
        return [f"first line {lines[0][:40]!r} is not a QGC WPL 100/110 header"]
    seq = 0
    for n, line in enumerate(lines[1:], start=2):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 12:
            return [f"line {n}: {len(fields)} fields, expected 12"]
        if fields[0] != str(seq):
            return [f"line {n}: seq {fields[0][:12]!r}, expected {seq}"]
        seq += 1
    return []


class MissionStore:
    """The vehicle's mission file at ``path`` (None: nothing is persisted)."""

    def __init__(self, path: Path | str | None):
        self.path: Path | None = None if path is None else Path(path)
        self.px4_numbering = False  # the mission last loaded was uploaded PX4-style

    def load(self) -> tuple[list[MissionItem] | None, list[str]]:
        """(items, warnings). items is None when there is no usable file (missing or damaged).

        A damaged file is moved to ``<path>.corrupt`` (replacing an older one) and named in the
        warnings; a missing file gives (None, []). Never raises.
        """
        self.px4_numbering = False
        if self.path is None:
            return None, []
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return None, []
        except OSError as exc:
            return None, [f"{self.path}: cannot read ({exc.strerror or exc}); starting with an "
                          "empty mission"]
        items, problem = _read(self.path, raw)
        if problem is None:
            self.px4_numbering = _px4_numbering(raw)
            return items, []
        warnings = self.set_aside(problem)
        # the last good copy (written before every save): restored as the file, if sound
        bak = backup_path(self.path)
        try:
            bak_raw = bak.read_bytes()
        except OSError:
            return None, warnings
        items, problem = _read(bak, bak_raw)
        if problem is not None:
            return None, [*warnings, f"{bak}: damaged too ({problem})"]
        self.px4_numbering = _px4_numbering(bak_raw)
        try:
            atomic_write(self.path, bak_raw)
        except OSError as exc:
            warnings.append(f"{self.path}: cannot restore it ({exc.strerror or exc})")
        return items, [*warnings, f"{self.path}: the last good copy {bak} is used instead "
                                  f"({max(0, len(items or []) - 1)} items)"]

    def set_aside(self, why: str) -> list[str]:
        """Move the file to ``<path>.corrupt``; the warnings saying so. Never raises."""
        assert self.path is not None
        corrupt = self.path.with_name(self.path.name + CORRUPT_SUFFIX)
        warnings = [f"{self.path}: {why}; not used"]
        try:
            os.replace(self.path, corrupt)
        except OSError as exc:
            warnings.append(f"{self.path}: cannot move it to {corrupt} ({exc.strerror or exc})")
        else:
            warnings.append(f"{self.path}: kept as {corrupt}")
        return warnings

    def save(self, items: Sequence[MissionItem], px4_numbering: bool = False) -> None:
        """Replace the file with items (atomically), marked as uploaded PX4-style if so.
        Raises OSError if it cannot be written."""
        if self.path is None:
            return
        data = waypoints_text(items, px4_numbering).encode("ascii")
        atomic_write(backup_path(self.path), data)  # the last good copy first (see load)
        atomic_write(self.path, data)


def _px4_numbering(raw: bytes) -> bool:
    """Whether a sound file says its mission was uploaded PX4-style."""
    return any(line.strip() == PX4_NUMBERING for line in raw.decode("ascii").splitlines())


def _read(path: Path, raw: bytes) -> tuple[list[MissionItem] | None, str | None]:
    """(items, None) if raw (the contents of path) reads back cleanly, else (None, why)."""
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        return None, f"not ASCII text (byte {exc.start})"
    problems = _check_layout(text)
    if problems:
        return None, problems[0]
    try:
        return load_waypoints(path), None
    except (mavwp.MAVWPError, ValueError, OverflowError, OSError) as exc:
        return None, f"unreadable: {exc}"


__all__ = [
    "CORRUPT_SUFFIX",
    "MissionStore",
    "PX4_NUMBERING",
    "PreciseWPLoader",
    "WPL_HEADER",
    "load_waypoints",
    "save_waypoints",
    "waypoints_text",
]
