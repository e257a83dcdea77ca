"""The ground tools: the GroundStation API, ``heli-gcs``, missions, scenarios, the report and
the bench."""

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)
