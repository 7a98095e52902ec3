"""rerun entities of the pick-and-place study (issue #6), added by ``replay.viz.log_to_rrd``.

- ``fields/<aol|orl|asl|ael>/u``: ``LineStrips2D``, the activation u(x, t) over the field (x in
  cm, 0-49.5) at every tick of a DNF run; ``fields/<name>/threshold``: the output threshold
  (u = 0) as a static grey line, ``fields/<name>/objects``: the objects' field positions.
- ``world/table``, ``world/container``: static boxes; ``world/hand/pose/sphere`` and
  ``world/robot/ee_pose/sphere``: the 5 cm spheres the collision metric uses, following the hand
  and the end effector.
- ``pick_and_place/events``: ``TextLog`` of the robot's targets (the run's ``command/target_id``
  changes), the person's targets, grasps and places, and each collision's onset.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from replay.log import Log
from replay.metrics.pick_and_place import SPHERE_RADIUS_M
from replay.run import Run
from replay.viz import ViewHook, send_text, time_index

FIELD_NAMES = ("aol", "orl", "asl", "ael")
TITLES = {
    "aol": "AOL (hand)",
    "orl": "ORL (objects)",
    "asl": "ASL (inferred object)",
    "ael": "AEL (robot target)",
}


def is_pick_and_place(log: Log) -> bool:
    return log.metadata.get("scenario") == "pick-and-place" or "container" in dict(
        log.metadata.get("scenario_description", {}) or {}
    )


def send_fields(rec: rr.RecordingStream, run: Run) -> None:
    from replay.pipelines.dnf import sample_positions

    x = sample_positions()
    for name in FIELD_NAMES:
        s = run.outputs.streams.get(f"debug/{name}")
        if s is None or s.values.shape[1] != len(x):
            continue
        strips = [np.stack([x, np.nan_to_num(row, nan=0.0)], axis=1) for row in s.values]
        rec.send_columns(
            f"fields/{name}/u", time_index(s.t_ns), rr.LineStrips2D.columns(strips=strips), strict=True
        )
        rec.log(f"fields/{name}/u", rr.LineStrips2D.from_fields(colors=[(31, 119, 180)]), static=True)
        rec.log(
            f"fields/{name}/threshold",
            rr.LineStrips2D([[[x[0], 0.0], [x[-1], 0.0]]], colors=[(150, 150, 150)]),
            static=True,
        )


def _collision_onsets(log: Log, run: Run | None) -> list[tuple[int, str]]:
    from replay.metrics.pick_and_place import CONTACT_M, _robot_target
    from replay.metrics.signals import held_at

    if run is None or "hand/pose" not in log or "robot/ee_pose" not in log or "truth/human_target" not in log:
        return []
    hand = log["hand/pose"]
    ee = held_at(log["robot/ee_pose"], hand.t_ns)[:, :3]
    h = np.nan_to_num(held_at(log["truth/human_target"], hand.t_ns)[:, 0], nan=-1.0)
    r = _robot_target(run, hand.t_ns)
    if r is None:
        return []
    hit = (np.linalg.norm(hand.values[:, :3] - ee, axis=1) < CONTACT_M) & (h >= 0) & (h == r)
    onset = np.flatnonzero(hit & ~np.concatenate([[False], hit[:-1]]))
    goals = list(run.outputs.metadata.get("goals", []))
    return [
        (int(hand.t_ns[i]), goals[int(h[i])] if int(h[i]) < len(goals) else str(int(h[i]))) for i in onset
    ]


def send_pick_and_place(rec: rr.RecordingStream, log: Log, run: Run | None) -> None:
    """Everything above; a no-op for other scenarios."""

    if not is_pick_and_place(log):
        return
    task = dict(log.metadata.get("scenario_description", {}) or {})
    rec.log(
        "world/table",
        rr.Boxes3D(centers=[[0.0, 0.0, 0.0]], half_sizes=[[0.3, 0.3, 0.005]], colors=[(200, 190, 170)]),
        static=True,
    )
    if "container" in task:
        rec.log(
            "world/container",
            rr.Boxes3D(
                centers=[task["container"]], half_sizes=[[0.06, 0.06, 0.04]], colors=[(120, 120, 200)]
            ),
            static=True,
        )
    for path, color in (
        ("world/hand/pose/sphere", (31, 119, 180)),
        ("world/robot/ee_pose/sphere", (214, 39, 40)),
    ):
        rec.log(path, rr.Ellipsoids3D(half_sizes=[[SPHERE_RADIUS_M] * 3], colors=[color]), static=True)
    times, texts = [], []
    for e in log.events:
        if e.kind in ("target", "change_of_mind", "grasp", "place"):
            times.append(e.t_ns)
            who = e.data.get("by", "human")
            texts.append(f"{who} {e.kind} {e.data.get('object', '')}")
    if run is not None:
        send_fields(rec, run)
        for e in run.outputs.events:
            if e.kind == "target_change":
                times.append(e.t_ns)
                texts.append(f"robot target {e.data.get('target') or 'none'}")
    for t, obj in _collision_onsets(log, run):
        times.append(t)
        texts.append(f"COLLISION over {obj}")
    send_text(rec, "pick_and_place/events", times, texts)


def views(log: Log, run: Run | None) -> list:
    """The blueprint's extra views: one 2-D plot per field of the run."""
    if run is None or not is_pick_and_place(log):
        return []
    return [
        rrb.Spatial2DView(origin=f"/fields/{n}", name=TITLES[n])
        for n in FIELD_NAMES
        if f"debug/{n}" in run.outputs
    ] + [rrb.TextLogView(origin="/pick_and_place", name="targets & collisions")]


#: the study's view hook (entry point ``hrc_replay.views``)
VIEW = ViewHook("pick-and-place", send_pick_and_place, views)
