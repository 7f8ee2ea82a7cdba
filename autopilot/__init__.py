"""tandem-autopilot: EKF, the paper's adaptive sliding loops, commander, MAVLink HIL link."""

import os as _os
from importlib import metadata as _metadata

# One BLAS thread: the autopilot's matrices are small (the EKF's 8 x 8, the planner's expm), and
# on a busy machine a threaded OpenBLAS made each small product ~200 times slower (docs/planner.md).
# Set before numpy is first imported; a value the user set wins.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

try:
    __version__ = _metadata.version("tandem")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "unknown"
