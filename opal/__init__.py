"""OPAL: the per-frame stereo obstacle detector and the clip format."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("opal-rover")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+source"
