"""rerun view of co-manipulation logs and runs (the study's view hook).

- ``world/object/pose/box``: the carried box (``scenario_description.box``);
- ``patterns/true``: ``TextLog`` of ``truth/pattern``'s changes (WH, CD, CP);
- with a run, ``world/run/goal``: the robot's goal (``command/target``) as a red wireframe box of
  the box's size, and ``patterns/predicted``: ``TextLog`` of ``debug/pattern``'s changes.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from replay.log import Log, Stream
from replay.run import Run
from replay.viz import COLORS, ViewHook, send_text, time_index

PATTERN_NAMES = ("WH", "CD", "CP")


def carried_box(log: Log) -> dict | None:
    """The carried box of a co-manipulation log (``scenario_description.box``), or None."""
    box = dict(log.metadata.get("scenario_description", {}) or {}).get("box")
    return box if isinstance(box, dict) and "size_m" in box and "object/pose" in log else None


def pattern_changes(rec: rr.RecordingStream, path: str, s: Stream) -> None:
    """A ``TextLog`` row wherever an index stream of interaction patterns changes (WH, CD, CP)."""
    idx = np.nan_to_num(s.values[:, 0], nan=-1.0)
    at = np.flatnonzero(np.diff(idx, prepend=-2.0) != 0)
    names = [PATTERN_NAMES[int(idx[i])] if 0 <= idx[i] < len(PATTERN_NAMES) else "-" for i in at]
    send_text(rec, path, s.t_ns[at].tolist(), names)


def send_comanipulation(rec: rr.RecordingStream, log: Log, run: Run | None) -> None:
    """The carried box at ``object/pose``, the robot's goal as a red wireframe box of the same size,
    and the true and predicted interaction patterns as text timelines (``patterns/...``)."""
    box = carried_box(log)
    if box is None:
        return
    half = [v / 2 for v in box["size_m"]]
    rec.log("world/object/pose/box", rr.Boxes3D(half_sizes=[half], colors=[(190, 170, 140)]), static=True)
    if "truth/pattern" in log:
        pattern_changes(rec, "patterns/true", log["truth/pattern"])
    if run is None:
        return
    if "debug/pattern" in run.outputs:
        pattern_changes(rec, "patterns/predicted", run.outputs["debug/pattern"])
    target = run.outputs.streams.get("command/target")
    if target is not None:
        ok = np.isfinite(target.values[:, :3]).all(axis=1)
        goals = rr.Boxes3D.columns(centers=target.values[ok, :3], half_sizes=[half] * int(ok.sum()))
        rec.send_columns(
            "world/run/goal", time_index(target.t_ns), goals.partition(ok.astype(np.int32)), strict=True
        )
        rec.log(
            "world/run/goal",
            rr.Boxes3D.from_fields(colors=[COLORS["robot/wrench"]], fill_mode="MajorWireframe"),
            static=True,
        )


#: the study's view hook (entry point ``hrc_replay.views``)
VIEW = ViewHook("comanipulation", send_comanipulation)
