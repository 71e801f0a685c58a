"""rc-offline: transfer robot policies across robots and tasks by reward compensation."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rc-offline")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+local"
