"""The survival of a margin run: :class:`SurvivalWatch` ends a run once its outcome is certain,
:func:`survived` reads the verdict from its metrics."""

from __future__ import annotations

import math
from typing import Any

from gcs_tools import scenario
from gcs_tools.report.flights.cases import MARGIN_MAX_PATH_M

FAULTED = {"Xu": ("Xu",), "Ac": ("Ac",), "Alon": ("Alon",), "col": ("Zcol", "Ncol")}


class SurvivalWatch:
    """When a margin run's outcome is certain; the ``stop`` hook of ``scenario.run_inproc``.

    Fails at once when the vehicle leaves the ``corridor_m`` corridor around the path (a crash
    ends the flight anyway). Declares survival early only for a controller whose prediction
    model is the faulted one: the oracle (given the true model at the fault), or the adaptive
    MPC once its estimate of every faulted parameter is within ``tol`` (10 %) of the truth.
    Then it waits until, with the model still right and the vehicle within ``on_path_m`` of the
    path at no less than ``min_speed`` of the mission speed, the course has turned through a
    full circle: every direction of flight -- every split of the speed between u and v, which
    is what an Xu or Ac fault acts on -- has been flown at cruise speed with the fault in. The
    rest of the double circle repeats that loop and lands slower, with the same model. The
    standard MPC's model never matches a fault, so its runs fly to the end (they can fail
    minutes after the fault). The early verdict is checked in the full run: the largest value
    declared survived early is flown again to the end (``VALIDATE_SPEEDS``).

    The early survival is OFF by default (``early_survival``): that check refuted it. In the
    full campaign the oracle at 3 m/s with Xu = 2.0 (case 1) was declared survived at 38.6 s and,
    flown to the end, crashed at 55.4 s (5 of 6 early verdicts held). The report's margins fail
    runs early (crash, corridor) and otherwise fly every run to the mission's end.
    """

    def __init__(self, scn: scenario.Scenario, controller: str, corridor_m: float,
                 on_path_m: float = 1.0, min_speed: float = 0.8, tol: float = 0.10,
                 early_survival: bool = False) -> None:
        f0 = scn.faults[0]
        self.early_survival = early_survival
        self.fault_t = float(f0["at_s"])
        self.names = FAULTED[f0["param"]]
        self.oracle = controller == "oracle"
        self.learns = controller == "fta-mpc"
        self.speed = float(scn.mission["speed_mps"]) if scn.mission else 0.0
        self.corridor_m, self.on_path_m = corridor_m, on_path_m
        self.min_speed, self.tol = min_speed, tol
        self.turned = 0.0  # rad, signed, since the conditions last held
        self.course: float | None = None
        self._idx: list[int] | None = None

    def _identified(self, truth, out) -> bool:
        if self.oracle:
            return True
        est = out.estimate
        if self._idx is None:
            self._idx = [est.theta_names.index(n) for n in self.names]
        for i, n in zip(self._idx, self.names, strict=True):
            tv = getattr(truth.params, n)
            if abs(est.theta[i] - tv) > self.tol * abs(tv):
                return False
        return True

    def __call__(self, t: float, truth, out, path_err: float | None) -> str | None:
        if path_err is not None and path_err > self.corridor_m:
            return f"failed: left the {self.corridor_m:g} m corridor at {t:.1f} s"
        if not self.early_survival or not (self.oracle or self.learns) or t < self.fault_t \
                or path_err is None:
            return None
        v = truth.vel_ned_mps
        if (path_err > self.on_path_m or math.hypot(v[0], v[1]) < self.min_speed * self.speed
                or not self._identified(truth, out)):
            self.turned, self.course = 0.0, None
            return None
        c = math.atan2(v[1], v[0])
        if self.course is not None:
            self.turned += math.remainder(c - self.course, 2 * math.pi)
        self.course = c
        if abs(self.turned) >= 2 * math.pi:
            return f"survived: model right and a full turn on the path at {t:.1f} s"
        return None


def survived(m: dict[str, Any]) -> bool:
    """A margin run's survival.

    A watched run (no window) survives if it completed the mission without a crash and within
    MARGIN_MAX_PATH_M of the path, or was declared survived early by its SurvivalWatch. A
    windowed run (``--quick``) survives if it has not crashed by the window's end and stayed
    within MARGIN_MAX_PATH_M of the path.
    """
    stopped = m.get("stopped") or ""
    if stopped.startswith("survived"):
        return True
    if stopped.startswith("failed") or m["crashed"]:
        return False
    pe = m.get("max_path_error_m")
    if pe is not None and pe > MARGIN_MAX_PATH_M:
        return False
    windowed = (m.get("job") or {}).get("window_s") is not None
    return bool(windowed or m["completed"])

