"""The parameter core (lib.params) and the MAVLink parameter protocol over it (lib.mavlink.params).

Pure and fast: no sockets, no clocks; files only under tmp_path.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.lib.mavlink.params import ParamProtocol, normalise_param_id
from autopilot.lib.mavlink.statustext import split_statustext
from autopilot.lib.params import ParamDef, ParamError, ParamStore, ParamTable, fmt_value

SYSID, COMPID = 1, 1
GCS_SYSID, GCS_COMPID = 255, 190

DEFS = [
    ParamDef("SIM_RATE_HZ", "float", 1000.0, 50.0, 10000.0, "Hz", "physics rate"),
    ParamDef("SIM_SPEEDUP", "float", 1.0, 0.1, 100.0, "", "real-time speed factor"),
    ParamDef("SIM_SEED", "int", 1, 0, 2**24, "", "random seed", reboot_required=True),
    ParamDef("SIM_WIND_SPD", "float", 0.0, 0.0, 0.3, "m/s", "mean wind speed"),
    ParamDef("FLT_ACT_MODE", "int", 0, 0, 3, "", "actuator fault mode",
             choices={0: "off", 1: "lock", 2: "hardover", 3: "float"}),
    ParamDef("FLT_XU_SCALE", "float", 1.0, 0.0, 2.0, "", "Xu step factor"),
]


def make_table() -> ParamTable:
    return ParamTable(DEFS)


def make_store(path: Path | None = None) -> ParamStore:
    return ParamStore(make_table(), path)


def make_proto(store: ParamStore, **kw) -> ParamProtocol:
    return ParamProtocol(store, mavlink2.MAVLink(None, SYSID, COMPID), SYSID, COMPID, **kw)


GCS = mavlink2.MAVLink(None, GCS_SYSID, GCS_COMPID)


def over_the_wire(msg):
    """msg packed by the GCS and parsed back, as the vehicle receives it."""
    return mavlink2.MAVLink(None, SYSID, COMPID).parse_char(msg.pack(GCS))


def types(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


def snapshot(store: ParamStore):
    return dict(store.items()), store.saved(), {n: store.source(n) for n, _ in store.items()}


# -- definitions and table ---------------------------------------------------------------------


def test_paramdef_validates_at_definition():
    with pytest.raises(ValueError, match="16"):
        ParamDef("SIM_WAY_TOO_LONG_NAME", "float", 0, 0, 1, "", "x")
    with pytest.raises(ValueError, match="uppercase"):
        ParamDef("sim_rate", "float", 0, 0, 1, "", "x")
    with pytest.raises(ValueError, match="default"):
        ParamDef("SIM_X", "float", 2, 0, 1, "", "x")
    with pytest.raises(ValueError, match="kind"):
        ParamDef("SIM_X", "double", 0, 0, 1, "", "x")
    with pytest.raises(ValueError, match="integer"):
        ParamDef("SIM_X", "int", 0.5, 0, 1, "", "x")
    with pytest.raises(ValueError, match="one non-empty line"):
        ParamDef("SIM_X", "float", 0, 0, 1, "", "two\nlines")
    with pytest.raises(ValueError, match="choices"):
        ParamDef("SIM_X", "int", 5, 0, 9, "", "x", choices={0: "a"})
    with pytest.raises(ValueError, match="2\\*\\*24"):
        ParamDef("SIM_X", "int", 0, 0, 2**31, "", "x")


def test_table_order_lookup_and_duplicates():
    table = make_table()
    assert table.names() == [d.name for d in DEFS]
    assert table.index_of("SIM_SEED") == 2
    assert table.at(2).name == "SIM_SEED"
    assert table["sim_seed"].name == "SIM_SEED"  # case-insensitive, as AP_Param::find
    assert table.get("NOPE") is None and "NOPE" not in table
    with pytest.raises(IndexError):
        table.at(len(DEFS))
    with pytest.raises(ValueError, match="declared twice"):
        ParamTable([*DEFS, DEFS[0]])


def test_param_error_codes_match_mavlink():
    for code in ParamError:
        assert getattr(mavlink2, f"MAV_PARAM_ERROR_{code.name}") == code.value


# -- store: values and refusals ----------------------------------------------------------------


def test_defaults():
    store = make_store()
    assert store.count == len(DEFS)
    assert dict(store.items()) == store.defaults() == {d.name: d.default for d in DEFS}
    assert store["SIM_RATE_HZ"] == 1000.0 and store.get("SIM_SEED") == 1
    assert isinstance(store["SIM_SEED"], int)
    assert store.source("SIM_SEED") == "default"
    assert store.load_warnings == []


def test_set_ok_and_listener_called():
    store = make_store()
    seen = []
    store.subscribe(lambda name, value: seen.append((name, value)))
    result = store.set("SIM_RATE_HZ", 400)
    assert result.ok and result.value == 400.0 and result.reason == ""
    assert result.error == ParamError.NO_ERROR
    assert store["SIM_RATE_HZ"] == 400.0 and store.source("SIM_RATE_HZ") == "set"
    assert store.set("SIM_SEED", 7.0).value == 7 and isinstance(store["SIM_SEED"], int)
    assert seen == [("SIM_RATE_HZ", 400.0), ("SIM_SEED", 7)]


def test_unsubscribe():
    store = make_store()
    seen = []
    unsubscribe = store.subscribe(lambda name, value: seen.append(name))
    unsubscribe()
    store.set("SIM_RATE_HZ", 400)
    assert seen == []


@pytest.mark.parametrize(
    ("name", "value", "error", "reason"),
    [
        ("SIM_RATE_HZ", 5e6, ParamError.VALUE_OUT_OF_RANGE,
         "SIM_RATE_HZ: 5e6 out of range [50, 10000] Hz"),
        ("SIM_RATE_HZ", 10.0, ParamError.VALUE_OUT_OF_RANGE,
         "SIM_RATE_HZ: 10 out of range [50, 10000] Hz"),
        ("SIM_RATE_HZ", math.nan, ParamError.VALUE_OUT_OF_RANGE,
         "SIM_RATE_HZ: nan is not a finite number"),
        ("SIM_RATE_HZ", -math.inf, ParamError.VALUE_OUT_OF_RANGE,
         "SIM_RATE_HZ: -inf is not a finite number"),
        ("SIM_RATE_HZ", "fast", ParamError.VALUE_OUT_OF_RANGE,
         "SIM_RATE_HZ: 'fast' is not a number"),
        ("SIM_RATE_HZ", None, ParamError.VALUE_OUT_OF_RANGE,
         "SIM_RATE_HZ: None is not a number"),
        ("SIM_SEED", 1.5, ParamError.VALUE_OUT_OF_RANGE, "SIM_SEED: 1.5 is not an integer"),
        ("SIM_SEED", -1, ParamError.VALUE_OUT_OF_RANGE,
         "SIM_SEED: -1 out of range [0, 16777216]"),
        ("FLT_ACT_MODE", 7, ParamError.VALUE_OUT_OF_RANGE,
         "FLT_ACT_MODE: 7 out of range [0, 3]"),
        ("NO_SUCH_PARAM", 1.0, ParamError.DOES_NOT_EXIST, "NO_SUCH_PARAM: unknown parameter"),
    ],
)
def test_every_refusal_changes_nothing(tmp_path, name, value, error, reason):
    path = tmp_path / "p.parm"
    store = make_store(path)
    store.set("SIM_SPEEDUP", 2.0)
    store.override("FLT_XU_SCALE", 0.5)
    before, file_before = snapshot(store), path.read_bytes()
    seen = []
    store.subscribe(lambda n, v: seen.append(n))
    result = store.set(name, value)
    assert not result.ok
    assert result.error == error and result.reason == reason
    if name in store:
        assert result.value == store[name]
    else:
        assert math.isnan(result.value)
    assert snapshot(store) == before and path.read_bytes() == file_before and seen == []
    again = store.override(name, value)  # same checks for overrides
    assert (again.ok, again.reason) == (False, reason) and snapshot(store) == before


def test_bad_enum_choice_refused():
    table = ParamTable([ParamDef("FLT_MODE", "int", 0, 0, 9, "", "mode",
                                 choices={0: "off", 1: "lock", 5: "float"})])
    store = ParamStore(table)
    result = store.set("FLT_MODE", 3)
    assert not result.ok and result.error == ParamError.VALUE_OUT_OF_RANGE
    assert result.reason == "FLT_MODE: 3 is not one of 0=off, 1=lock, 5=float"
    assert store["FLT_MODE"] == 0
    assert store.set("FLT_MODE", 5).ok


def test_float32_rounded_bound_is_accepted_as_the_bound():
    store = make_store()
    wire = struct.unpack("<f", struct.pack("<f", 0.3))[0]
    assert wire > 0.3
    result = store.set("SIM_WIND_SPD", wire)
    assert result.ok and store["SIM_WIND_SPD"] == 0.3
    assert not store.set("SIM_WIND_SPD", 0.300001).ok


def test_override_not_persisted_and_replaced_by_set(tmp_path):
    path = tmp_path / "p.parm"
    store = make_store(path)
    seen = []
    store.subscribe(lambda n, v: seen.append((n, v)))
    assert store.override("SIM_RATE_HZ", 200).ok
    assert store["SIM_RATE_HZ"] == 200 and store.source("SIM_RATE_HZ") == "override"
    assert seen == [("SIM_RATE_HZ", 200.0)]
    assert not path.exists()  # nothing explicitly set yet
    store.set("SIM_SPEEDUP", 3.0)
    assert "SIM_RATE_HZ" not in path.read_text()
    assert make_store(path)["SIM_RATE_HZ"] == 1000.0
    store.set("SIM_RATE_HZ", 300)
    assert store.source("SIM_RATE_HZ") == "set" and make_store(path)["SIM_RATE_HZ"] == 300.0


# -- store: persistence ------------------------------------------------------------------------


def test_persistence_round_trip_saves_only_set_values(tmp_path):
    path = tmp_path / "state" / "sitl.parm"
    store = make_store(path)
    store.set("SIM_RATE_HZ", 400.0)
    store.set("SIM_SEED", 42)
    store.set("SIM_SPEEDUP", 0.1)
    store.override("FLT_XU_SCALE", 1.5)
    names = [line.split()[0] for line in path.read_text().splitlines()
             if line and not line.startswith("#")]
    assert names == ["SIM_RATE_HZ", "SIM_SPEEDUP", "SIM_SEED"]  # table order, set ones only
    again = make_store(path)
    assert again.load_warnings == []
    assert again["SIM_RATE_HZ"] == 400.0 and again["SIM_SEED"] == 42
    assert again["SIM_SPEEDUP"] == 0.1  # repr round-trips floats exactly
    assert again["FLT_XU_SCALE"] == 1.0 and again.source("FLT_XU_SCALE") == "default"
    assert again.saved() == {"SIM_RATE_HZ": 400.0, "SIM_SPEEDUP": 0.1, "SIM_SEED": 42}


def test_atomic_write_leaves_no_temp_files(tmp_path):
    path = tmp_path / "p.parm"
    store = make_store(path)
    for rate in (100, 200, 300):
        store.set("SIM_RATE_HZ", rate)
    store.save_file(tmp_path / "export.parm")
    # no temp files; the last good copy beside the file (autopilot.lib.atomic.backup_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export.parm", "p.parm", "p.parm.bak"]


def test_failed_save_refuses_and_changes_nothing(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    store = make_store(blocker / "p.parm")  # the parent is a file: every write fails
    result = store.set("SIM_RATE_HZ", 400)
    assert not result.ok and result.error == ParamError.PERMISSION_DENIED
    assert "not saved" in result.reason and store["SIM_RATE_HZ"] == 1000.0


def test_missing_file_gives_defaults(tmp_path):
    store = make_store(tmp_path / "absent.parm")
    assert dict(store.items()) == store.defaults() and store.load_warnings == []
    assert not (tmp_path / "absent.parm").exists()


@pytest.mark.parametrize(
    ("content", "expect_in_warnings"),
    [
        (b"SIM_RATE_HZ 400\nBOGUS_PARAM 3\n", "BOGUS_PARAM: unknown parameter"),
        (b"SIM_RATE_HZ 400\nSIM_SEED 1.5\n", "SIM_SEED: 1.5 is not an integer"),
        (b"SIM_RATE_HZ 400\nSIM_SPEEDUP 1e9\n", "SIM_SPEEDUP: 1e9 out of range"),
        (b"SIM_RATE_HZ 400\nSIM_SPEEDUP nan\n", "not a finite number"),
        (b"SIM_RATE_HZ 400\nSIM_SPEEDUP fast\n", "'fast' is not a number"),
        (b"SIM_RATE_HZ 400\nSIM_SPE", "expected 'NAME VALUE'"),  # truncated mid-line
        (b"SIM_RATE_HZ 400\nSIM_SPEEDUP 2 3\n", "expected 'NAME VALUE'"),
        (b"SIM_RATE_HZ 400\n\x00\x00\x00\x00\n", "expected 'NAME VALUE'"),
        (b"SIM_RATE_HZ 400\n\xff\xfe\x80garbage 1\n", "not valid UTF-8"),
    ],
)
def test_bad_lines_reported_skipped_and_copy_kept(tmp_path, content, expect_in_warnings):
    path = tmp_path / "p.parm"
    path.write_bytes(content)
    store = make_store(path)
    assert any(expect_in_warnings in w for w in store.load_warnings), store.load_warnings
    assert store["SIM_RATE_HZ"] == 400.0  # the good line still counts
    assert store["SIM_SPEEDUP"] == 1.0 and store["SIM_SEED"] == 1  # the bad ones: defaults
    corrupt = tmp_path / "p.parm.corrupt"
    assert corrupt.read_bytes() == content
    store.set("SIM_SEED", 9)  # the next save rewrites the file, the copy stays
    assert corrupt.read_bytes() == content
    assert make_store(path).load_warnings == []


@pytest.mark.parametrize("content", [b"\x00" * 512, bytes(range(256)) * 8, b"\xff", b"#"])
def test_totally_corrupt_file_never_crashes(tmp_path, content):
    path = tmp_path / "p.parm"
    path.write_bytes(content)
    store = make_store(path)
    assert dict(store.items()) == store.defaults()
    if content != b"#":
        assert store.load_warnings
        assert (tmp_path / "p.parm.corrupt").read_bytes() == content


def test_unreadable_path_reported(tmp_path):
    path = tmp_path / "p.parm"
    path.mkdir()  # a directory where the file should be
    store = make_store(path)
    assert dict(store.items()) == store.defaults()
    assert any("cannot read" in w for w in store.load_warnings)


def test_comments_and_other_tools_formats(tmp_path):
    path = tmp_path / "in.parm"
    path.write_text(
        "# MAVProxy\nSIM_RATE_HZ      400.000000   # inline comment\n\n"
        "SIM_SPEEDUP,2.5\n"  # Mission Planner
        "1\t1\tSIM_SEED\t77\t6\n"  # QGroundControl
    )
    store = make_store()
    assert store.load_file(path) == []
    assert (store["SIM_RATE_HZ"], store["SIM_SPEEDUP"], store["SIM_SEED"]) == (400.0, 2.5, 77)


def test_gcs_load_and_save_files(tmp_path):
    own = tmp_path / "own.parm"
    store = make_store(own)
    store.override("SIM_SPEEDUP", 4.0)
    export = tmp_path / "export.parm"
    store.save_file(export)  # param save: every current value
    exported = dict(line.split() for line in export.read_text().splitlines()
                    if not line.startswith("#"))
    assert list(exported) == [d.name for d in DEFS] and float(exported["SIM_SPEEDUP"]) == 4.0

    incoming = tmp_path / "incoming.parm"
    incoming.write_text("SIM_RATE_HZ 250\nSIM_SEED 3\nBOGUS 1\n")
    seen = []
    store.subscribe(lambda n, v: seen.append((n, v)))
    warnings = store.load_file(incoming)  # param load: applied as set, so persisted
    assert len(warnings) == 1 and "BOGUS" in warnings[0]
    assert seen == [("SIM_RATE_HZ", 250.0), ("SIM_SEED", 3)]
    again = make_store(own)
    assert again["SIM_RATE_HZ"] == 250.0 and again["SIM_SEED"] == 3
    assert again["SIM_SPEEDUP"] == 1.0  # the override was never saved


def test_fmt_value():
    assert [fmt_value(x) for x in (5e6, 50.0, 0.05, 7, 1e-7, math.inf)] == [
        "5e6", "50", "0.05", "7", "1e-7", "inf"]


# -- protocol ----------------------------------------------------------------------------------


def test_request_list_returns_all_with_count_and_indices():
    store = make_store()
    proto = make_proto(store)
    out = proto.handle(over_the_wire(GCS.param_request_list_encode(SYSID, COMPID)))
    assert types(out) == ["PARAM_VALUE"] * len(DEFS)
    assert [m.param_index for m in out] == list(range(len(DEFS)))
    assert {m.param_count for m in out} == {len(DEFS)}
    assert [m.param_id for m in out] == [d.name for d in DEFS]
    assert [m.param_value for m in out] == [float(d.default) for d in DEFS]
    by_name = {m.param_id: m.param_type for m in out}
    assert by_name["SIM_RATE_HZ"] == mavlink2.MAV_PARAM_TYPE_REAL32
    assert by_name["SIM_SEED"] == mavlink2.MAV_PARAM_TYPE_INT32
    for m in out:
        m.pack(proto.mav)  # every reply is a valid message


def test_request_read_by_name_and_index():
    store = make_store()
    store.set("SIM_SEED", 5)
    proto = make_proto(store)
    out = proto.handle(over_the_wire(GCS.param_request_read_encode(SYSID, COMPID, b"SIM_SEED",
                                                                    -1)))
    assert types(out) == ["PARAM_VALUE"]
    assert (out[0].param_id, out[0].param_value, out[0].param_index) == ("SIM_SEED", 5.0, 2)
    out = proto.handle(over_the_wire(GCS.param_request_read_encode(SYSID, COMPID, b"", 0)))
    assert types(out) == ["PARAM_VALUE"] and out[0].param_id == "SIM_RATE_HZ"


def test_request_read_unknown_gives_param_error_and_statustext():
    proto = make_proto(make_store())
    out = proto.handle(over_the_wire(GCS.param_request_read_encode(SYSID, COMPID, b"NOPE", -1)))
    assert types(out) == ["PARAM_ERROR", "STATUSTEXT"]
    err = out[0]
    assert err.error == mavlink2.MAV_PARAM_ERROR_DOES_NOT_EXIST and err.param_id == "NOPE"
    assert (err.target_system, err.target_component) == (GCS_SYSID, GCS_COMPID)
    assert "NOPE" in out[1].text
    out = proto.handle(over_the_wire(GCS.param_request_read_encode(SYSID, COMPID, b"", 99)))
    assert types(out) == ["PARAM_ERROR", "STATUSTEXT"] and out[0].param_index == 99


def test_set_ok_answers_param_value():
    store = make_store()
    proto = make_proto(store)
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_RATE_HZ", 400.0,
                               mavlink2.MAV_PARAM_TYPE_REAL32)
    out = proto.handle(over_the_wire(msg))
    assert types(out) == ["PARAM_VALUE"]
    assert (out[0].param_id, out[0].param_value, out[0].param_index) == ("SIM_RATE_HZ", 400.0, 0)
    assert store["SIM_RATE_HZ"] == 400.0


def test_set_reboot_required_says_so():
    proto = make_proto(make_store())
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_SEED", 3.0, mavlink2.MAV_PARAM_TYPE_INT32)
    out = proto.handle(msg)
    assert types(out) == ["PARAM_VALUE", "STATUSTEXT"] and "reboot" in out[1].text


def test_refused_set_answers_held_value_error_and_reason():
    store = make_store()
    proto = make_proto(store)
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_RATE_HZ", 5e6, mavlink2.MAV_PARAM_TYPE_REAL32)
    out = proto.handle(over_the_wire(msg))
    assert types(out) == ["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"]
    value, err, text = out
    assert value.param_value == 1000.0 and value.param_id == "SIM_RATE_HZ"  # the value held
    assert err.error == mavlink2.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE and err.param_index == 0
    assert text.severity == mavlink2.MAV_SEVERITY_WARNING
    assert text.text == "SIM_RATE_HZ: 5e6 out of range [50, 10000] Hz"
    assert store["SIM_RATE_HZ"] == 1000.0
    for m in out:
        m.pack(proto.mav)


def test_unknown_set_gives_param_error_but_no_param_value():
    store = make_store()
    proto = make_proto(store)
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_NOPE", 1.0, mavlink2.MAV_PARAM_TYPE_REAL32)
    out = proto.handle(over_the_wire(msg))
    assert types(out) == ["PARAM_ERROR", "STATUSTEXT"]
    assert out[0].error == mavlink2.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert out[1].severity == mavlink2.MAV_SEVERITY_ERROR and "SIM_NOPE" in out[1].text
    assert dict(store.items()) == store.defaults()


def test_oversized_name_nan_and_wrong_types_refused_without_exceptions():
    store = make_store()
    proto = make_proto(store)
    long_name = GCS.param_set_encode(SYSID, COMPID, b"SIM_RATE_HZ_TOO_LONG", 400.0, 9)
    out = proto.handle(long_name)  # built in-process: longer than the wire allows
    assert types(out) == ["PARAM_ERROR", "STATUSTEXT"] and "over 16 characters" in out[1].text
    for bad in (math.nan, math.inf, "400", None, [400.0]):
        msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_RATE_HZ", 0.0, 9)
        msg.param_value = bad
        out = proto.handle(msg)
        assert types(out) == ["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"]
        assert out[0].param_value == 1000.0
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_RATE_HZ", 400.0, 9)
    msg.param_id = 12345
    assert types(proto.handle(msg)) == ["PARAM_ERROR", "STATUSTEXT"]
    msg.param_id, msg.target_system = b"SIM_RATE_HZ", "1"
    assert proto.handle(msg) == []
    assert proto.handle(None) == [] and proto.handle(object()) == []
    assert dict(store.items()) == store.defaults()


def test_param_id_as_bytes_with_nuls_is_normalised():
    store = make_store()
    proto = make_proto(store)
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_SEED", 4.0, 6)
    msg.param_id = b"SIM_SEED\x00\x00\x00\x00\x00\x00\x00\x00"
    assert types(proto.handle(msg)) == ["PARAM_VALUE", "STATUSTEXT"] and store["SIM_SEED"] == 4
    assert normalise_param_id("SIM_SEED\x00junk") == "SIM_SEED"
    assert normalise_param_id(b"ABC\x00\x00") == "ABC" and normalise_param_id(3) is None


def test_target_filtering():
    store = make_store()
    proto = make_proto(store)
    for ts, tc in [(2, COMPID), (SYSID, 2), (2, 0), (3, 4)]:
        assert proto.handle(GCS.param_request_list_encode(ts, tc)) == []
        assert proto.handle(GCS.param_set_encode(ts, tc, b"SIM_RATE_HZ", 400.0, 9)) == []
    assert store["SIM_RATE_HZ"] == 1000.0
    for ts, tc in [(0, 0), (SYSID, 0), (0, COMPID), (SYSID, COMPID)]:
        assert len(proto.handle(GCS.param_request_list_encode(ts, tc))) == len(DEFS)
    assert proto.handle(GCS.heartbeat_encode(6, 8, 0, 0, 0)) == []  # not a parameter message


def test_broadcast_for_a_parameter_we_do_not_have_is_left_to_its_owner():
    proto = make_proto(make_store())
    assert proto.handle(GCS.param_set_encode(SYSID, 0, b"MPC_HORIZON", 10.0, 9)) == []
    assert proto.handle(GCS.param_request_read_encode(SYSID, 0, b"MPC_HORIZON", -1)) == []
    loud = make_proto(make_store(), answer_unknown_on_broadcast=True)
    out = loud.handle(GCS.param_set_encode(SYSID, 0, b"MPC_HORIZON", 10.0, 9))
    assert types(out) == ["PARAM_ERROR", "STATUSTEXT"]


def test_int_params_round_trip_as_float_casts():
    store = make_store()
    proto = make_proto(store)
    big = 2**24 - 3
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_SEED", float(big),
                               mavlink2.MAV_PARAM_TYPE_INT32)
    out = proto.handle(over_the_wire(msg))
    assert store["SIM_SEED"] == big and isinstance(store["SIM_SEED"], int)
    reply = out[0]
    assert reply.param_type == mavlink2.MAV_PARAM_TYPE_INT32 and reply.param_value == float(big)
    wire = reply.pack(proto.mav)
    received = mavlink2.MAVLink(None, GCS_SYSID, GCS_COMPID).parse_char(wire)
    assert received.param_value == float(big)
    # the 4 value bytes are the float32 of the number (a cast), not the int32's bytes (PX4)
    assert struct.pack("<f", float(big)) in wire
    assert struct.pack("<i", big) not in wire


def test_bytewise_encoded_int_is_refused():
    store = make_store()
    proto = make_proto(store)
    bytewise = struct.unpack("<f", struct.pack("<i", 5))[0]  # how PX4 sends int 5
    msg = GCS.param_set_encode(SYSID, COMPID, b"SIM_SEED", bytewise, 6)
    assert types(proto.handle(over_the_wire(msg))) == ["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"]
    assert store["SIM_SEED"] == 1


def test_statustext_split():
    assert split_statustext("short") == ["short"]
    long_reason = "FLT_ACT_MODE: 7 is not one of " + ", ".join(f"{i}=mode{i}" for i in range(12))
    lines = split_statustext(long_reason)
    assert 1 < len(lines) <= 3 and all(len(line) <= 50 for line in lines)
    assert " ".join(lines).startswith("FLT_ACT_MODE: 7 is not one of 0=mode0")
    assert split_statustext("x" * 500)[-1].endswith("...")
    assert all(len(line) <= 50 for line in split_statustext("é" * 80))


def test_long_reason_split_into_statustexts():
    choices = {i: f"fault_mode_{i}" for i in range(10)}
    table = ParamTable([ParamDef("FLT_MODE", "int", 0, 0, 20, "", "mode", choices=choices)])
    proto = make_proto(ParamStore(table))
    out = proto.handle(GCS.param_set_encode(SYSID, COMPID, b"FLT_MODE", 15.0, 6))
    assert types(out)[:2] == ["PARAM_VALUE", "PARAM_ERROR"]
    texts = [m for m in out if m.get_type() == "STATUSTEXT"]
    assert len(texts) >= 2 and all(len(m.text) <= 50 for m in texts)
    for m in texts:
        m.pack(proto.mav)


# -- property ----------------------------------------------------------------------------------

NAMES = st.one_of(st.sampled_from([d.name for d in DEFS]), st.text(max_size=20),
                  st.binary(max_size=20))
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                   st.floats(allow_nan=True, allow_infinity=True),
                   st.integers(min_value=-(2**40), max_value=2**40))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sets=st.lists(st.tuples(NAMES, VALUES, st.sampled_from([0, COMPID])), max_size=8))
def test_random_param_sets_never_raise_or_leave_range(sets):
    store = make_store()
    proto = make_proto(store, answer_unknown_on_broadcast=True)
    for name, value, component in sets:
        msg = GCS.param_set_encode(SYSID, component, b"", 0.0, 9)
        msg.param_id, msg.param_value = name, value
        out = proto.handle(msg)
        assert out and all(m.get_type() in ("PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT")
                           for m in out)
        for pdef in store.table:
            held = store[pdef.name]
            assert math.isfinite(held) and pdef.min <= held <= pdef.max
            if pdef.kind == "int":
                assert isinstance(held, int)
            if pdef.choices is not None:
                assert held in pdef.choices
