"""The example metric, registered with ``@metric`` when the entry point ``example-speed`` (group
``hrc_replay.metrics``) loads this module."""

import numpy as np

from replay.metrics import metric


@metric("example-speed", "m/s", "example", lower_is_better=True)
def example_speed(run):
    """Peak norm of the commanded linear velocity (``command/twist`` vx, vy, vz) over the run's ticks."""
    v = run.outputs["command/twist"].values[:, :3]
    return float(np.linalg.norm(v, axis=1).max()) if len(v) else float("nan")
