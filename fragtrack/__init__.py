"""fragtrack: 3D tracking, shape, volume and mass of impact fragments from high-speed footage."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fragtrack")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
