"""fieldgrid gateway: bus tools, simulator and operator terminal for the fieldgrid ECU."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fieldgrid")
except PackageNotFoundError:  # pragma: no cover - running from a bare source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
