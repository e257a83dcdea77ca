"""The wind sweep of the report (gcs_tools.report.wind_sweep): fta-mpc's search capped at the
oracle's margin, the shortfall score, the jobs' wind and core overrides, and the quick section
flown on the campaign runner."""

from __future__ import annotations

import json

import pytest

from gcs_tools.report import Section, wind_sweep
from gcs_tools.report.flights import Job, make_scenario, oracle_ceiling, run_jobs, survived


def _search(bis, rule) -> None:
    """The campaign's order without flights: the oracle first, fta-mpc seeded with it."""
    ceiling = oracle_ceiling(bis)
    for b in sorted(bis, key=lambda b: b.controller != "oracle"):
        c = ceiling(b)
        if c is not None:
            b.seed_from(c)
        while (v := b.next_value()) is not None:
            b.update(v, rule(b.controller, v))


def _cell(rule, speed=3.0):
    size = wind_sweep.Size((1,), (speed,), (wind_sweep.wind(3.0, 0.0, 0.5),))
    bis = wind_sweep.plan(size)
    _search(bis, rule)
    return bis, wind_sweep.score(bis)


@pytest.mark.unit
def test_fta_mpc_short_of_the_oracle_is_a_shortfall_and_searched_below():
    bis, sc = _cell(lambda c, v: v <= (2.6 if c == "oracle" else 1.1))
    oracle, fta = bis
    assert fta.probes[0] == (oracle.margin, False)  # the oracle's margin first
    assert fta.margin <= 1.1 < fta.bad <= oracle.margin
    assert sc["shortfalls"] == 1 and sc["n_cells"] == 1
    (c,) = sc["cells"]
    assert c["shortfall"] and c["fta_failed_at"] == fta.bad
    (line,) = wind_sweep.shortfall_lines(sc)
    assert "the oracle survives 2.5, fta-mpc fails" in line and "3 m/s from 0 deg" in line


@pytest.mark.unit
def test_fta_mpc_surviving_the_oracles_margin_takes_one_flight():
    bis, sc = _cell(lambda c, v: v <= 2.6)
    oracle, fta = bis
    assert fta.probes == [(oracle.margin, True)]
    assert sc["shortfalls"] == 0 and not sc["cells"][0]["shortfall"]


@pytest.mark.unit
def test_nothing_to_fly_when_the_oracle_survives_no_probe():
    bis, sc = _cell(lambda c, v: False)
    oracle, fta = bis
    assert oracle.probes and not oracle.verified
    assert fta.done and fta.probes == []
    assert sc["shortfalls"] == 0 and sc["oracle_survives_none"] == 1


@pytest.mark.unit
def test_the_collective_factor_caps_from_the_other_side():
    # case 4: smaller is worse; the oracle survives down to 0.05, fta-mpc only to 0.3
    size = wind_sweep.Size((4,), (1.0,), ((),))
    bis = wind_sweep.plan(size)
    _search(bis, lambda c, v: v >= (0.05 if c == "oracle" else 0.3))
    oracle, fta = bis
    assert oracle.margin >= 0.05 and fta.margin >= 0.3 > fta.bad >= oracle.margin
    assert wind_sweep.score(bis)["shortfalls"] == 1


@pytest.mark.unit
def test_the_sizes_cover_the_wind_range_and_directions():
    full = wind_sweep.SIZES["full"]
    speeds = [dict(w).get("speed_mps", 0.0) for w in full.winds]
    turbs = [dict(w).get("turb_mps", 0.0) for w in full.winds]
    dirs = {dict(w).get("from_deg") for w in full.winds if w}
    assert min(speeds) == 0.0 and max(speeds) == 5.0 and max(turbs) == 1.0
    assert dirs == set(wind_sweep.DIRECTIONS)
    assert full.cases == (1, 2, 3, 4) and len(full.seeds) >= 2
    for name, size in wind_sweep.SIZES.items():
        bis = wind_sweep.plan(size)
        assert len(bis) == 2 * size.cells, name
        assert all(b.core == wind_sweep.CORE for b in bis)


@pytest.mark.unit
def test_a_job_flies_its_wind_and_core_settings_and_refuses_a_bad_wind():
    w = wind_sweep.wind(4.0, 90.0, 0.8)
    scn = make_scenario(Job("fault-case-1", "oracle", wind=w, core=wind_sweep.CORE))
    assert scn.wind == dict(w) and scn.core["wind_states"] is True
    assert make_scenario(Job("fault-case-1", "oracle")).core.get("wind_states", True) is True
    with pytest.raises(ValueError, match="wind speed_mps"):
        make_scenario(Job("fault-case-1", "oracle", wind=(("speed_mps", -1.0),)))
    with pytest.raises(ValueError, match="unknown wind keys"):
        make_scenario(Job("fault-case-1", "oracle", wind=(("gust", 1.0),)))
    with pytest.raises(ValueError, match="size"):
        wind_sweep.run(None, size="huge")  # type: ignore[arg-type]


@pytest.mark.unit
def test_the_section_tabulates_a_shortfall():
    bis, sc = _cell(lambda c, v: v <= (2.6 if c == "oracle" else 1.1))
    md = "\n".join(wind_sweep.table_md(sc))
    assert "**yes**" in md and "3 m/s from 0 deg, turb 0.5" in md


def test_the_quick_sweep_on_the_campaign_runner(tmp_path):
    cache = tmp_path / "cache"
    s = wind_sweep.run(tmp_path, quick=True, workers=1, cache_dir=cache)
    assert "from the cache" not in s.markdown and s.numbers["jobs_cached"] == 0
    assert isinstance(s, Section) and s.title == wind_sweep.TITLE
    for f in s.files:
        assert (tmp_path / f).stat().st_size > 0, f
    assert "(wind_sweep.png)" in s.markdown and "Shortfalls" in s.markdown
    data = json.loads((tmp_path / "wind_sweep.json").read_text())
    assert data["n_cells"] == wind_sweep.SIZES["quick"].cells == len(data["cells"])
    (c,) = data["cells"]
    oracle = json.loads(c["oracle"]["probes"])
    fta = json.loads(c["fta-mpc"]["probes"])
    assert [v for v, _ in oracle] == [1.0]  # the quick size's one probe
    # fta-mpc flies the oracle's fault only when the oracle survived it, and the score is
    # what the probes say
    assert bool(fta) == oracle[0][1]
    assert c["shortfall"] == (oracle[0][1] and not fta[0][1])
    assert data["shortfalls"] == int(c["shortfall"])
    # the same job flown again gives the same verdict (seeded)
    job = Job("fault-case-1", "oracle", speed_mps=3.0, fault_value=1.0, window_s=20.0,
              wind=tuple(c["wind"].items()), core=wind_sweep.CORE)
    (res,) = run_jobs([job], workers=1)
    assert survived(res) == oracle[0][1]
    # run again on its cache (a stopped report resumed): nothing flies, the same cells, and
    # the section says where its runs came from (its time is this run's only)
    again = wind_sweep.run(tmp_path / "again", quick=True, workers=1, cache_dir=cache)
    assert again.numbers["jobs_cached"] == len(oracle) + len(fta)
    assert json.loads((tmp_path / "again" / "wind_sweep.json").read_text())["cells"] == \
        data["cells"]
    assert f"({len(oracle) + len(fta)} of the runs taken from the cache" in again.markdown
