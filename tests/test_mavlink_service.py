"""The microservice base that the parameter and mission protocols share."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink.params import ParamProtocol
from autopilot.lib.mavlink.service import Microservice, int_field, source
from autopilot.mission_protocol import MissionServer


class Echo(Microservice):
    HANDLERS = {"PARAM_REQUEST_LIST": "_on_list"}

    def _on_list(self, msg, tag):
        return [tag]


def _msg(target_system: int, target_component: int, src=(255, 190)):
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    m = mav.param_request_list_encode(target_system, target_component)
    m.pack(mav)  # fills the header, as a received message has it
    return mavlink.MAVLink(None).decode(bytearray(m.get_msgbuf()))


def test_dispatch_by_type_and_address():
    svc = Echo(mavlink.MAVLink(None, srcSystem=1, srcComponent=1), 1, 1)
    assert svc.handle(_msg(1, 1), "ctx") == ["ctx"]
    assert svc.handle(_msg(0, 0), "ctx") == ["ctx"]  # broadcast
    assert svc.handle(_msg(2, 1), "ctx") == []  # another system
    assert svc.handle(_msg(1, 25), "ctx") == []  # another component
    assert svc.handle(object(), "ctx") == []  # not a message at all


def test_fields_and_headers_of_hand_built_messages():
    class Bare:
        target_system = True  # a bool is not a field value
    assert int_field(Bare(), "target_system") is None
    assert int_field(Bare(), "missing") is None
    assert source(Bare()) is None
    assert source(_msg(1, 1, src=(7, 42))) == (7, 42)


def test_both_protocols_stand_on_it():
    assert issubclass(ParamProtocol, Microservice) and issubclass(MissionServer, Microservice)
    assert set(ParamProtocol.HANDLERS) == {"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ",
                                           "PARAM_SET"}
    assert "MISSION_ITEM_INT" in MissionServer.HANDLERS
