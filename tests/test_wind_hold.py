"""WindHold: the wind axes a fault's identification holds, how hard, and their roll-back."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.core_config import CoreConfig
from autopilot.wind_hold import WindHold

pytestmark = pytest.mark.unit


def test_a_hold_sets_the_wind_noise_once_and_frees_it_when_it_ends():
    cfg = CoreConfig(wind_states=True)
    q = np.array([1.0, 2.0, 3.0])
    wh = WindHold(cfg, q)
    assert wh.noise(0.0) is None  # nothing held: the filter's noise is right
    # a parameter opened at t 10 s in calm air: north and east held hard (the floor's scale)
    assert wh.hold((0, 1), 10.0, soft=False) == [0, 1]
    got = wh.noise(10.0)
    assert got is not None
    assert np.allclose(got, q * [cfg.wind_hold_scale, cfg.wind_hold_scale, 1.0])
    assert wh.noise(10.02) is None  # unchanged: not set again
    # opened again while held: no axis is fresh (nothing to roll back), the hold extends
    assert wh.hold((0, 1), 11.0, soft=False) == []
    assert wh.until == [11.0 + cfg.wind_hold_s] * 2 + [-np.inf]
    # when it ends the free noise comes back
    got = wh.noise(11.0 + cfg.wind_hold_s)
    assert got is not None and np.array_equal(got, q)


def test_a_jumps_soft_hold_is_hardened_by_another_faults_hold():
    cfg = CoreConfig(wind_states=True)
    q = np.ones(3)
    wh = WindHold(cfg, q)
    wh.hold((2,), 5.0, soft=True)  # a jump's fault: its wind separated already
    soft = wh.noise(5.0)
    assert soft is not None and soft[2] == pytest.approx(cfg.jump_wind_scale)
    wh.hold((2,), 6.0, soft=False)  # another fault's, while held: hard from now on
    hard = wh.noise(6.0)
    assert hard is not None and hard[2] == pytest.approx(cfg.wind_hold_scale)


def test_a_rolled_back_axis_returns_to_its_average_before_the_fault_and_the_others_stay():
    cfg = CoreConfig(wind_states=True)
    wh = WindHold(cfg, np.ones(3))
    P0 = np.diag([0.04, 0.09, 0.16])
    for k in range(200):  # 4 s at 50 Hz of a wind of 2 ft/s north, then the fault moves it
        t = 0.02 * k
        w = np.array([2.0 if t < 3.0 else 6.0, -1.0, 0.5])
        wh.record(t, (w, P0.copy()))
    w_now, P_now = np.array([6.0, -1.0, 0.5]), np.full((3, 3), 0.01) + np.eye(3)
    rolled = wh.rolled_back(3.0 - 0.02, [0], (w_now.copy(), P_now.copy()))
    assert rolled is not None
    w, P = rolled
    assert w[0] == pytest.approx(2.0) and np.array_equal(w[1:], w_now[1:])
    assert P[0, 0] == pytest.approx(0.04 * cfg.wind_hold_p_scale)
    assert P[0, 1] == P[1, 0] == P[0, 2] == 0.0  # held: uncorrelated with the free axes
    assert np.array_equal(P[1:, 1:], P_now[1:, 1:])
    assert wh.rolled_back(-1.0, [0], (w_now, P_now)) is None  # nothing kept from then
