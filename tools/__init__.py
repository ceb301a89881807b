"""How a person drives it: the gidrmbo command line, datasets, injection, reports, benchmarks."""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("gidrmbo")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"
