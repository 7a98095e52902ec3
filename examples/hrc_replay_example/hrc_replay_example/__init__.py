"""An example hrc-replay plugin package: a controller and a metric, registered by entry points."""

__version__ = "0.1.0"
