"""Flight experiments (dissertation chapter 6), regenerated in process beside its numbers.

Parts: the nominal double circle (6.1, figures 52-56: the MPCs against the dissertation's
H-infinity loop-shaping controller, autopilot/hinf.py, and the LQI), the stability tests (6.2,
figures 57-59), passive robustness (Xu = +0.3, figures 60-64) and its sweep in Xu (6.3: the MPC
against the H-infinity controller, with that design's weights, gamma and epsilon), fault cases
1-4 (6.4, figures 65-89) and the fault margins: for each fault case and mission speed, the
largest fault each controller survives, found by bisection on the fault magnitude.

Every flight is a :class:`Job` (a scenario shipped in gcs_tools/scenarios, a controller and
overrides of the mission speed, the fault and the duration), flown by :func:`run_job` with
``scenario.run_inproc`` seeded from the scenario's seed, so the same job always gives the same
result, wherever it runs. A backend runs jobs: :class:`LocalBackend` (a process pool, the
default) or :class:`RayBackend` (``ray.remote(run_job)``, the optional ``ray`` extra; a local
Ray or a cluster). :func:`campaign` keeps the backend's slots busy: the fixed flights first,
then the margin probes (each bisection proposes its next probe as soon as its last one is
back), then the validation runs; the results depend only on the jobs, not on the order they
finish in, so both backends give the same numbers (tests/test_report_margins.py). In the full
run a cell whose fta-mpc and oracle brackets straddle 90 % of the oracle's margin is searched
further (:func:`refine_to_line`) until the brackets decide it or reach 1/32 of the tolerance.

Survival of a margin run (full run): the mission completed (landed) without a crash and never
more than ``MARGIN_MAX_PATH_M`` from the path. :class:`SurvivalWatch` ends a run as soon as it
has failed (a crash, or a corridor exit); every other run flies to the mission's end. An early
"survived" verdict (the model right and a full turn flown on the path after the fault) exists
as an option, off: its check (``VALIDATE_SPEEDS``: the largest value declared survived early,
flown again to the end) refuted it once in six. ``--quick`` keeps a windowed criterion (no
crash within 40 s of the fault), weaker, to stay CI-sized.

Size: ``--quick`` flies 16 flights (4 of them the Xu sweep, 40 s after the fault) and 6 margin
runs; the full run flies 34 flights (the sweep's 12 and fault cases 1-4 with fta-mpc, mpc and
the oracle, whole missions) and the margins of 4 cases x 3
controllers x 5 speeds. The section reports its own run time.

The modules, in the order a run uses them (each imports only those above it):

- ``cases``: the settings (controllers, speeds, the survival corridor) and the fault cases.
- ``watch``: :class:`SurvivalWatch` and :func:`survived`, a margin run's verdict.
- ``jobs``: :class:`Job` and :func:`run_job`, one flight.
- ``backends``: :class:`LocalBackend`, :class:`RayBackend`, :func:`run_jobs`.
- ``margins``: :class:`Bisection` and :func:`campaign`, the margin searches and the flights
  flown together on a backend.
- ``figures``: the PNG figures; ``tables``: the Markdown, the CSV files.
- ``experiments``: :func:`plan` (what a run flies) and each experiment's share of the section.
- ``section``: :func:`run`, the section: plan, fly, write each experiment, flights.json.
"""

from __future__ import annotations

from gcs_tools.report.flights.backends import LocalBackend, RayBackend, make_backend, run_jobs
from gcs_tools.report.flights.cases import (
    CASES,
    CONTROLLERS,
    FULL_STEPS,
    MARGIN_MAX_PATH_M,
    NOMINAL_CONTROLLERS,
    QUICK_NOTE,
    SCENARIO_SPEED,
    SPEEDS_FULL,
    TITLE,
    VALIDATE_SPEEDS,
)
from gcs_tools.report.flights.experiments import plan
from gcs_tools.report.flights.jobs import TRACE_EVERY, Job, make_scenario, run_job
from gcs_tools.report.flights.margins import (
    Bisection,
    CampaignResult,
    bisect_margins,
    campaign,
    early_validation,
    fault_case_flight,
    oracle_ceiling,
    refine_to_line,
)
from gcs_tools.report.flights.section import run
from gcs_tools.report.flights.tables import margin_method, margin_table_rows
from gcs_tools.report.flights.watch import FAULTED, SurvivalWatch, survived

__all__ = ["Job", "Bisection", "run", "run_job", "run_jobs", "bisect_margins", "survived",
           "plan",
           # also importable from here, as before the split (a raw file pickles CampaignResult
           # and Bisection; one written before it names them as gcs_tools.report.flights.*)
           "TITLE", "CONTROLLERS", "NOMINAL_CONTROLLERS", "SPEEDS_FULL", "SCENARIO_SPEED",
           "TRACE_EVERY", "MARGIN_MAX_PATH_M", "FULL_STEPS", "VALIDATE_SPEEDS", "QUICK_NOTE",
           "CASES", "FAULTED", "make_scenario", "SurvivalWatch", "LocalBackend", "RayBackend",
           "make_backend", "CampaignResult", "campaign", "fault_case_flight", "oracle_ceiling",
           "early_validation", "margin_method", "margin_table_rows", "refine_to_line"]
