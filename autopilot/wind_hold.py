"""The wind a fault's identification holds: which axes of the joint filter's wind are held, how
hard, and how gusty the air was when the hold began.

While a parameter is identified the wind estimate on the axes that could explain its departure
(:data:`autopilot.core_config.WIND_HOLD_AXES`: north and east for Xu and the cyclic parameters,
down for the collective's) is held: its random walk scaled down and its belief rolled back to
before the fault moved it, so the filter explains the fault by the parameter and not by a
changed wind. How hard: a hold a jump began (its wind already separated by the jump) is soft
(CoreConfig.jump_wind_scale); another's follows the air's gustiness when it began (hard in calm
air, :meth:`WindHold.held_scale` between calm and gusty air), never below
CoreConfig.wind_hold_scale.

Data in, data out: the flight core hands in the filter's wind belief and sets the noise and
belief this returns (:class:`autopilot.core.FlightCore` is the only caller).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from autopilot.core_config import GUST_SAMPLE_S, GUST_TAU_S, CoreConfig

Belief = tuple[np.ndarray, np.ndarray]  # (wind (3,), its covariance (3, 3)), ft/s


class WindHold:
    """The hold of the wind's three axes (north, east, down) and the gust measure."""

    def __init__(self, cfg: CoreConfig, q_wind: np.ndarray) -> None:
        self.cfg = cfg
        self.q = q_wind  # the free wind's random walk (the filter's wind noise)
        self.until = [-math.inf] * 3  # each axis held until
        self.held: tuple[bool, ...] = (False, False, False)  # ... in force in the filter
        self.soft = [False] * 3  # a held axis held softly (CoreConfig.jump_wind_scale)
        self._soft_in_force: tuple[bool, ...] = (False, False, False)
        # a held axis's random walk, as a fraction of the free one's, from the air's gustiness
        # when the hold began (held_scale); 0: held hard
        self.walk = [0.0] * 3
        self._walk_in_force: tuple[float, ...] = (0.0, 0.0, 0.0)
        # the air's gustiness as the free wind estimate shows it (GUST_SAMPLE_S increments of
        # the horizontal wind, their mean square over GUST_TAU_S, (ft/s)^2), sampled with time
        self._gust_ms = 0.0
        self._gust_last: tuple[float, np.ndarray, float] | None = None  # (t, wind, its var)
        self._gust_hist: deque[tuple[float, float]] = deque()
        self._hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque()  # (t, *belief)

    def rearm(self) -> None:
        """A new flight: no hold, and the last flight's wind samples forgotten (the caller sets
        the free noise, :attr:`q`, again)."""
        self.until = [-math.inf] * 3
        self.held = (False, False, False)
        self.soft = [False] * 3
        self.walk = [0.0] * 3
        self._gust_last = None
        self._hist.clear()

    def record(self, t_s: float, belief: Belief) -> None:
        """The filter's wind belief at t_s, kept 2 wind_rollback_s (what a hold rolls back to)."""
        self._hist.append((t_s, *belief))
        while self._hist[0][0] < t_s - 2 * self.cfg.wind_rollback_s:
            self._hist.popleft()

    def noise(self, t_s: float) -> np.ndarray | None:
        """The wind's random walk for the holds in force at t_s, when it changed since the last
        call (None: the filter's is still right)."""
        hold = tuple(t_s < h for h in self.until)
        soft = tuple(self.soft)
        walk = tuple(self.walk)
        if hold == self.held and soft == self._soft_in_force and walk == self._walk_in_force:
            return None
        self.held, self._soft_in_force, self._walk_in_force = hold, soft, walk
        cfg = self.cfg
        scale = np.array([(cfg.jump_wind_scale if s else max(w, cfg.wind_hold_scale))
                          if h else 1.0 for h, s, w in zip(hold, soft, walk, strict=True)])
        return self.q * scale

    def extend(self, axes: Sequence[int], t_s: float) -> None:
        """A fault in force: the axes held now stay held at least wind_hold_s more."""
        for a in axes:
            if self.held[a]:
                self.until[a] = max(self.until[a], t_s + self.cfg.wind_hold_s)

    def hold(self, axes: Sequence[int], t_s: float, soft: bool) -> list[int]:
        """A parameter opened at t_s: its axes held for wind_hold_s (softly for a jump's
        fault); the axes not held before (their hold just begun, which the caller rolls back)."""
        cfg = self.cfg
        fresh = [a for a in axes if t_s >= self.until[a]]
        walk = self.held_scale(self.gustiness(t_s - cfg.wind_rollback_s))
        for a in axes:
            if a in fresh:
                self.soft[a] = soft
                self.walk[a] = walk
            elif not soft:
                self.soft[a] = False
        for a in axes:
            self.until[a] = max(self.until[a], t_s + cfg.wind_hold_s)
        return fresh

    def rolled_back(self, t_s: float, axes: Sequence[int], belief: Belief) -> Belief | None:
        """The belief with these axes back to the one at t_s (before the fault moved them: the
        mean over wind_rollback_avg_s before it, not one noisy sample), held (their covariance
        scaled by wind_hold_p_scale, uncorrelated); the other axes kept. None: nothing kept
        from before t_s."""
        past = [h for h in self._hist if h[0] <= t_s]
        if not past:
            return None
        avg = [h for h in past if h[0] >= t_s - self.cfg.wind_rollback_avg_s] or past[-1:]
        w_then = np.mean([h[1] for h in avg], axis=0)
        P_then = past[-1][2]
        w, P = belief
        ax = np.array(sorted(axes))
        w[ax] = w_then[ax]
        P[ax, :] = 0.0
        P[:, ax] = 0.0
        P[np.ix_(ax, ax)] = P_then[np.ix_(ax, ax)] * self.cfg.wind_hold_p_scale
        return w, P

    def gust_sample(self, t_s: float, belief_of: Callable[[], Belief | None]) -> None:
        """The free wind estimate's horizontal change over the last GUST_SAMPLE_S, into the
        mean square of such changes over GUST_TAU_S (a first-order average); belief_of: the
        filter's wind belief, asked for only when a sample is due."""
        if self._gust_last is not None and t_s - self._gust_last[0] < GUST_SAMPLE_S - 1e-9:
            return
        belief = belief_of()
        assert belief is not None
        w = belief[0][:2].copy()
        var = float(belief[1][0, 0] + belief[1][1, 1])
        # (CoreConfig.gust_converging_ratio: a change over which the variance fell by more is
        # the estimate converging, not the air moving: it only starts the next sample)
        last = self._gust_last
        if last is not None and last[2] <= self.cfg.gust_converging_ratio * var:
            d = w - last[1]
            k = min(1.0, (t_s - last[0]) / GUST_TAU_S)
            self._gust_ms += k * (float(d @ d) - self._gust_ms)
        self._gust_last = (t_s, w, var)
        self._gust_hist.append((t_s, self._gust_ms))
        while self._gust_hist[0][0] < t_s - 2 * self.cfg.wind_rollback_s - GUST_SAMPLE_S:
            self._gust_hist.popleft()

    def held_scale(self, gust_fps: float) -> float:
        """The held wind's random walk as a fraction of the free one's, for the gustiness
        gust_fps (ft/s, :meth:`gustiness`) the hold began in: 0 (held hard) at and below
        c = wind_gust_calm_fps, wind_hold_gust_scale from wind_gust_fps up, and between the two
        in proportion to the gust power above calm air's, (g^2 - c^2) / (wind_gust_fps^2 - c^2)
        (a random walk's increments have the variance of its spectral density: the gust power
        is what the held wind must still follow). Not above wind_hold_gust_scale: the measure
        also counts the wind estimate's convergence after a take-off (gustiness 1.2-2.1 at a
        fault 6 s into a mission), and a wind let free there traded with Xu (the full
        campaign's c15, Xu 2.79 at 2.64 m/s in 2.6 m/s of wind: crashed). c at or above
        wind_gust_fps: the step there."""
        cfg = self.cfg
        ref, calm = cfg.wind_gust_fps, cfg.wind_gust_calm_fps
        if gust_fps >= ref:
            return cfg.wind_hold_gust_scale
        if gust_fps <= calm:
            return 0.0
        return cfg.wind_hold_gust_scale * (gust_fps * gust_fps - calm * calm) / (
            ref * ref - calm * calm)

    def gustiness(self, t_s: float | None = None) -> float:
        """The rms change of the free horizontal wind estimate per GUST_SAMPLE_S (ft/s), as
        it was at t_s (the latest sample not after it; None: now): about 0.1 in calm air (the
        estimate's own noise), several times that in turbulence."""
        if t_s is None or not self._gust_hist:
            return math.sqrt(self._gust_ms)
        past = [v for t, v in self._gust_hist if t <= t_s]
        return math.sqrt(past[-1] if past else self._gust_hist[0][1])
