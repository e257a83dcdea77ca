"""The MAVLink parameter protocol over a :class:`~autopilot.lib.params.ParamStore`, purely.

:class:`ParamProtocol` turns one received message into the messages to send back; it never
touches a socket or a clock. The I/O wrapper feeds it every message and sends (and paces) what
it returns.

    PARAM_REQUEST_LIST  -> PARAM_VALUE for every parameter (param_count, param_index)
    PARAM_REQUEST_READ  -> PARAM_VALUE, by name when param_index == -1, else by index;
                           unknown: PARAM_ERROR DOES_NOT_EXIST + STATUSTEXT
    PARAM_SET           -> PARAM_VALUE with the value now held, also when refused; refused:
                           + PARAM_ERROR + STATUSTEXT with the reason; unknown name: PARAM_ERROR
                           DOES_NOT_EXIST + STATUSTEXT and no PARAM_VALUE (a GCS would cache a
                           parameter that does not exist)

Value encoding: every value travels as a float cast (MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
an int parameter holding 5 is sent as param_value 5.0 with param_type MAV_PARAM_TYPE_INT32.
PX4 instead encodes ints bytewise (the int32's bits reinterpreted as the float,
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot and MAVProxy use casts, and we match
ArduPilot. Int parameters are limited to +-2**24 (params.INT_LIMIT) so the cast is exact.
A GCS that sends bytewise ints has its value refused (a denormal float is not an integer).
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.lib.mavlink.service import Microservice, int_field, source
from autopilot.lib.params import NAME_MAX_LEN, ParamDef, ParamError, ParamStore, printable_name

# What the vehicle advertises in AUTOPILOT_VERSION.capabilities for this encoding.
PARAM_CAPABILITIES = mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT

_PARAM_TYPE = {"float": mavlink2.MAV_PARAM_TYPE_REAL32, "int": mavlink2.MAV_PARAM_TYPE_INT32}


def normalise_param_id(raw: object) -> str | None:
    """A param_id as pymavlink may hand it over (str, or bytes padded with NULs) -> str.

    None if it is neither. The text stops at the first NUL; surrounding blanks are dropped.
    """
    if isinstance(raw, (bytes, bytearray, memoryview)):
        raw = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    if not isinstance(raw, str):
        return None
    return raw.split("\x00", 1)[0].strip()


class ParamProtocol(Microservice):
    """Answers the parameter protocol for one component (target_system, target_component).

    ``mav`` is a pymavlink ``MAVLink`` object (``ardupilotmega.MAVLink(None, sysid, compid)``)
    used only to build messages. ``handle(msg)`` returns the messages to send, [] for anything
    not addressed to us or not a parameter message. It never raises for a malformed message;
    an exception from a store listener does propagate.

    On a broadcast (target_component 0), a request naming a parameter we do not have is left
    unanswered by default: another component on the same system (the plant behind the
    autopilot) may own it, and a DOES_NOT_EXIST from us would contradict its answer. Set
    ``answer_unknown_on_broadcast=True`` to answer those too.
    """

    HANDLERS = {"PARAM_REQUEST_LIST": "_on_request_list", "PARAM_REQUEST_READ": "_on_request_read",
                "PARAM_SET": "_on_set"}

    def __init__(self, store: ParamStore, mav: Any, target_system: int, target_component: int,
                 *, answer_unknown_on_broadcast: bool = False):
        super().__init__(mav, target_system, target_component)
        self.store = store
        self.answer_unknown_on_broadcast = answer_unknown_on_broadcast

    # -- entry points ----------------------------------------------------------------------

    def value_message(self, name_or_index: str | int) -> Any:
        """PARAM_VALUE for one parameter as held now (also to announce a change made locally,
        e.g. from a store listener). KeyError / IndexError if there is no such parameter."""
        table = self.store.table
        if isinstance(name_or_index, str):
            pdef = table[name_or_index]
        else:
            pdef = table.at(name_or_index)
        return self._value(pdef)

    def all_value_messages(self) -> list[Any]:
        return [self._value(pdef) for pdef in self.store.table]

    # -- handlers --------------------------------------------------------------------------

    def _on_request_list(self, msg: Any) -> list[Any]:
        return self.all_value_messages()

    def _on_request_read(self, msg: Any) -> list[Any]:
        index = int_field(msg, "param_index")
        if index is None:
            index = -1
        table = self.store.table
        if index >= 0:
            if index < len(table):
                return [self._value(table.at(index))]
            if self.broadcast(msg) and not self.answer_unknown_on_broadcast:
                return []
            reason = f"param index {index} does not exist (count {len(table)})"
            return self._error(msg, "", index, ParamError.DOES_NOT_EXIST, reason,
                               mavlink2.MAV_SEVERITY_WARNING)
        name = normalise_param_id(getattr(msg, "param_id", None))
        pdef = self._lookup(name)
        if pdef is None:
            return self._unknown(msg, name)
        return [self._value(pdef)]

    def _on_set(self, msg: Any) -> list[Any]:
        name = normalise_param_id(getattr(msg, "param_id", None))
        pdef = self._lookup(name)
        if pdef is None:
            return self._unknown(msg, name)
        # param_type is not trusted: the table knows the type, and the value is a cast.
        result = self.store.set(pdef.name, getattr(msg, "param_value", None))
        out = [self._value(pdef)]
        index = self.store.table.index_of(pdef.name)
        if not result.ok:
            severity = (mavlink2.MAV_SEVERITY_ERROR
                        if result.error == ParamError.PERMISSION_DENIED
                        else mavlink2.MAV_SEVERITY_WARNING)
            out += self._error(msg, pdef.name, index, result.error, result.reason, severity)
        elif result.reboot_required:
            out += self.statustext(f"{pdef.name}: reboot required to take effect",
                                    mavlink2.MAV_SEVERITY_NOTICE)
        return out

    # -- helpers ---------------------------------------------------------------------------

    def _lookup(self, name: str | None) -> ParamDef | None:
        if name is None or not name or len(name) > NAME_MAX_LEN:
            return None
        return self.store.table.get(name)

    def _unknown(self, msg: Any, name: str | None) -> list[Any]:
        if self.broadcast(msg) and not self.answer_unknown_on_broadcast:
            return []
        shown = printable_name(name if name is not None else getattr(msg, "param_id", None))
        if name is not None and len(name) > NAME_MAX_LEN:
            reason = f"{shown}: name over {NAME_MAX_LEN} characters"
        elif not name:
            reason = "parameter with an empty name does not exist"
        else:
            reason = f"{shown}: unknown parameter"
        return self._error(msg, name or "", -1, ParamError.DOES_NOT_EXIST, reason,
                           mavlink2.MAV_SEVERITY_ERROR)

    def _value(self, pdef: ParamDef) -> Any:
        table = self.store.table
        index = table.index_of(pdef.name)
        assert index is not None
        return self.mav.param_value_encode(
            pdef.name.encode("ascii"),
            float(self.store[pdef.name]),  # a cast, also for ints (see the module docstring)
            _PARAM_TYPE[pdef.kind],
            len(table),
            index,
        )

    def _error(self, msg: Any, name: str, index: int | None, error: ParamError, reason: str,
               severity: int) -> list[Any]:
        param_id = name.encode("ascii", errors="replace")[:NAME_MAX_LEN]
        index = -1 if index is None or not -32768 <= index <= 32767 else index
        peer = source(msg) or (0, 0)  # PARAM_ERROR goes back to the sender; 0 if unknown
        err = self.mav.param_error_encode(*peer, param_id, index, int(error))
        return [err, *self.statustext(reason, severity)]


__all__ = [
    "PARAM_CAPABILITIES",
    "ParamProtocol",
    "normalise_param_id",
]
