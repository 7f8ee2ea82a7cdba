"""tandem-autopilot: EKF, the paper's adaptive sliding loops, commander, MAVLink HIL link."""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("tandem")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "unknown"
