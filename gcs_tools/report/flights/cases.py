"""The flight experiments' settings: the controllers, the mission speeds, the survival corridor,
and the four fault cases (the scenario, the faulted parameter(s), the dissertation's largest
controlled fault, and the margin search's range)."""

from __future__ import annotations

from typing import Any

TITLE = "Flight experiments (chapter 6)"
CONTROLLERS = ("fta-mpc", "mpc", "oracle")
# the nominal double circle and passive robustness: the dissertation's H-infinity comparison
# controller (hinf) beside the MPCs, and the project's LQI (baseline), not in the dissertation
NOMINAL_CONTROLLERS = ("fta-mpc", "mpc", "hinf", "baseline")
PASSIVE_CONTROLLERS = ("mpc", "hinf", "baseline")
# Dissertation 6.3's sweep: Xu values (beside passive robustness's 0.3) flown by these, on the
# passive-robustness flight; --quick two of them, stopped 40 s after the fault
XU_SWEEP_CONTROLLERS = ("mpc", "hinf")
XU_SWEEP_FULL = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
XU_SWEEP_QUICK = (1.0, 2.0)
QUICK_WINDOW_S = 40.0
# ... and the H-infinity design with its crossovers scaled by this, whose nominal linear loop
# holds Xu to about the dissertation's 0.3 (autopilot.hinf.xu_limit): Xu = +0.3 (and, in the
# full run, the nominal double circle)
HINF_SLOW_SCALE = 0.15
SPEEDS_FULL = (0.25, 0.5, 1.0, 2.0, 3.0)
SCENARIO_SPEED = 0.5  # the fault-case scenarios' own mission speed
MARGIN_MAX_PATH_M = 5.0
FULL_STEPS = 6  # at most this many halvings per margin in the full run (tol ends it first)
VALIDATE_SPEEDS = (3.0,)  # early "survived" verdicts flown again to the end at these
# The adaptive controller's goal (issue 16): at least this fraction of the oracle's margin in
# every cell; a cell whose brackets straddle the line is searched further, each time the wider
# of the two brackets halved, down to REFINE_TOL_FRACTION of the case's tolerance. At 1/8
# (0.0625 in Xu) fault case 2 at 3 m/s stayed undecided, 87-95 %: fta-mpc survives 1.25 and
# fails 1.3125, the oracle 1.375 and 1.4375. There the oracle survives 1.375 only when told
# the truth in the step's own cycle: told one cycle (20 ms) late it crashes, as at 1.39.
# Flown at finer values fta-mpc survives 1.28 and fails 1.295: 92-94 %. At 1/32 the
# campaign's own search gets there (a few more flights, in straddling cells only)
LINE = 0.9
REFINE_TOL_FRACTION = 1.0 / 32.0
QUICK_NOTE = " (--quick: fault case 3 only, case 1 margins at one speed)"

# Fault cases: the scenario, the faulted parameter(s) shown, the dissertation's largest
# controlled fault, and the bisection range (ok end assumed survivable, bad end the extreme).
CASES: dict[int, dict[str, Any]] = {
    1: {"scenario": "fault-case-1", "param": "Xu", "show": ("Xu",), "diss": 3.0,
        "ok": 0.0, "bad": 4.0, "tol": 0.5, "log": False, "label": "Xu step at 5 s (value)",
        "figs": "65-72"},
    2: {"scenario": "fault-case-2", "param": "Xu", "show": ("Xu",), "diss": 2.5,
        "ok": 0.0, "bad": 4.0, "tol": 0.5, "log": False, "label": "Xu step at 20 s (value)",
        "figs": "73-80"},
    3: {"scenario": "fault-case-3", "param": "Ac", "show": ("Ac",), "diss": 5.0,
        "ok": 0.644, "bad": 10.0, "tol": 1.2, "log": False, "label": "Ac step at 20 s (value)",
        "figs": "81-87"},
    4: {"scenario": "fault-case-4", "param": "col", "show": ("Zcol", "Ncol"), "diss": 0.05,
        "ok": 1.0, "bad": 0.01, "tol": 0.3, "log": True,
        "label": "Zcol, Ncol factor at 20 s (smallest)",
        "figs": "88-89"},
}


def fault_size(case: int, value: float) -> float:
    """How large a fault of `value` is, on the scale the margins are compared on (the oracle's
    fraction): the faulted value itself for Xu and Ac, the loss (1 - factor) for the
    collective's effectiveness."""
    return 1.0 - value if CASES[case]["log"] else value


def case_of(scenario_name: str) -> int:
    """The fault case a scenario is."""
    return next(k for k, v in CASES.items() if v["scenario"] == scenario_name)
