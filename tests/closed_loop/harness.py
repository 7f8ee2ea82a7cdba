"""The in-process lockstep flight, for the closed-loop tests: ``gcs_tools.lockstep`` (see its
docstring), re-exported here under the name the tests have always used."""
from gcs_tools.lockstep import Flight, LockstepError, fly, fly_summary  # noqa: F401
