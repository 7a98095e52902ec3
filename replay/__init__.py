"""hrc-replay: offline log replay and evaluation for human-robot collaboration research."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hrc-replay")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"
