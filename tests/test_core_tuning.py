"""The flight core's tuning reaches its parts: the joint filter's state process noise
(CoreConfig.q_x: None, the filter's default; CORE_STATE_NOISE, quieter velocities)."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.core import CORE_STATE_NOISE, CoreConfig, FlightCore
from autopilot.estimation import DEFAULT_STATE_NOISE
from autopilot.lib import model


@pytest.mark.unit
def test_the_core_passes_its_state_process_noise_to_the_filter():
    nominal = model.load("hover")
    q = np.diag(FlightCore(nominal, CoreConfig(q_x=CORE_STATE_NOISE)).ekf._Q0)[:13]
    assert np.allclose(q, CORE_STATE_NOISE)
    assert np.allclose(q[:3], 1e-3) and np.allclose(q[3:], DEFAULT_STATE_NOISE[3:])
    # the default: the joint filter's own; a wrong length is refused
    q0 = np.diag(FlightCore(nominal, CoreConfig()).ekf._Q0)[:13]
    assert np.allclose(q0, DEFAULT_STATE_NOISE)
    with pytest.raises(ValueError, match="q_x"):
        FlightCore(nominal, CoreConfig(q_x=(1e-3,) * 12))


@pytest.mark.unit
def test_the_jump_bank_tests_the_hypotheses_asked_for_and_refuses_unknown_ones():
    nominal = model.load("hover")
    core = FlightCore(nominal, CoreConfig())
    assert core.jump is not None
    assert set(core.jump.names) == {
        "col", "Xu", "Ac", "Alon", "wind_n", "wind_e", "wind_d"}
    assert [h for h, a in zip(core.jump.names, core.jump.act, strict=True) if a] == ["col"]
    assert FlightCore(nominal, CoreConfig(jump_hypotheses=())).jump is None  # off
    assert FlightCore(nominal, CoreConfig(controller="oracle")).jump is None  # told the truth
    with pytest.raises(ValueError, match="wind_x"):
        FlightCore(nominal, CoreConfig(jump_competitors=("wind_x",)))
    with pytest.raises(ValueError, match="Zw"):
        FlightCore(nominal, CoreConfig(jump_hypotheses=("Zw",)))


@pytest.mark.unit
def test_the_jump_bank_tests_only_what_the_filter_estimates():
    # EST_ may estimate fewer parameters (here Xu alone, as the bench's growth rows do): the
    # hypotheses whose parameters are not estimated are not tested, not an error
    nominal = model.load("hover")
    only_xu = FlightCore(nominal, CoreConfig(theta_names=("Xu",)))
    assert only_xu.jump is None  # the collective is not estimated: nothing to detect a jump of
    xu = FlightCore(nominal, CoreConfig(theta_names=("Xu",), jump_hypotheses=("Xu",)))
    assert xu.jump is not None and "Ac" not in xu.jump.names and "Xu" in xu.jump.names
    no_wind = FlightCore(nominal, CoreConfig(wind_states=False))
    assert no_wind.jump is not None and "wind_n" not in no_wind.jump.names
