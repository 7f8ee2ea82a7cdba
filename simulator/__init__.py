"""tandem-sim: the paper's planar-quadrotor plant, rotors, wind and sensors over MAVLink HIL."""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("tandem")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "unknown"
