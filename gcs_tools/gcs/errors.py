"""The ground station's errors: what the vehicle refused or did not answer, and why.

Every error is a :class:`GcsError` (a RuntimeError); the CLI prints its message as one line.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.params import fmt_value


def enum_name(enum: str, value: int) -> str:
    """'MAV_RESULT_DENIED' for enum_name('MAV_RESULT', 2); the number if unknown."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"


class GcsError(RuntimeError):
    """A request the vehicle refused or did not answer; the message says why."""


class LinkTimeout(GcsError, TimeoutError):
    """Nothing (or not the expected answer) arrived in time."""


class ParamRefused(GcsError):
    """PARAM_SET refused: ``reason`` is the vehicle's STATUSTEXT (or a description)."""

    def __init__(self, name: str, value: float, held: float | None, reason: str) -> None:
        self.name, self.value, self.held, self.reason = name, value, held, reason
        held_text = "" if held is None else f" (still {fmt_value(held)})"
        super().__init__(f"{name} = {fmt_value(value)} refused{held_text}: {reason}")


class CommandFailed(GcsError):
    """A COMMAND_ACK other than ACCEPTED: ``result`` (MAV_RESULT) and the STATUSTEXT reason."""

    def __init__(self, command: int, result: int, reason: str = "") -> None:
        self.command, self.result, self.reason = command, result, reason
        text = f"{enum_name('MAV_CMD', command)}: {enum_name('MAV_RESULT', result)}"
        super().__init__(f"{text}: {reason}" if reason else text)


class MissionError(GcsError):
    """A mission transfer refused (``result``: MAV_MISSION_RESULT) or never completed."""

    def __init__(self, what: str, result: int | None = None, reason: str = "") -> None:
        self.result = result
        text = what if result is None else f"{what}: {enum_name('MAV_MISSION_RESULT', result)}"
        super().__init__(f"{text}: {reason}" if reason else text)
