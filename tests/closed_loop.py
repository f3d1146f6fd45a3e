"""The one-process closed loop moved to deploy/closed_loop.py (a study tool too); re-exported
here so the tests that import it keep working."""

from deploy.closed_loop import (  # noqa: F401
    CRIO_ADDR,
    SERVICES,
    RunResult,
    Trace,
    dcm_error_rms,
    run_scenario,
)
