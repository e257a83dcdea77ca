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
