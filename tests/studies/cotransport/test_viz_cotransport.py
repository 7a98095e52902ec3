"""The co-transport rerun view on a hand-made chunking run: chunks, future force, blueprint."""

from __future__ import annotations

import numpy as np
import pytest
import rerun.blueprint as rrb

from replay.log import POSE_COLUMNS, WRENCH_COLUMNS, Log, Stream
from replay.run import Run, RunConfig
from replay.studies.cotransport.viz import replans
from replay.viz import FORCE_SCALE, blueprint_for, run_to_rrd
from tests.viz.test_viz import flat, read, times

TICK = 20_000_000
N_TICKS, CHUNK, EXECUTE = 35, 50, 10
T = np.arange(N_TICKS, dtype=np.int64) * TICK


def chunk_at(r: int) -> np.ndarray:
    """The chunk planned at re-plan r: 50 points 1 cm apart along x from x = r (m)."""
    return np.c_[r + 0.01 * np.arange(1, CHUNK + 1), np.zeros(CHUNK), np.full(CHUNK, 0.8)]


def future_at(r: int) -> np.ndarray:
    """The force predicted at re-plan r: frame k pushes (r + k) N along x."""
    f = np.zeros((CHUNK, 6))
    f[:, 0] = r + np.arange(CHUNK)
    return f


@pytest.fixture(scope="module")
def run() -> Run:
    plan = np.full((N_TICKS, CHUNK * 3), np.nan)
    future = np.full((N_TICKS, CHUNK * 6), np.nan)
    for i in range(2, N_TICKS):  # no chunk for the first two ticks, then a re-plan every 10
        r = (i - 2) // EXECUTE
        plan[i], future[i] = chunk_at(r).reshape(-1), future_at(r).reshape(-1)
    ee = np.zeros((N_TICKS, 7))
    ee[:, 0], ee[:, 2], ee[:, 6] = 0.001 * np.arange(N_TICKS), 0.8, 1.0
    wrench = np.zeros((N_TICKS, 6))
    wrench[:, 0] = 100.0 + np.arange(N_TICKS)  # 100 + i N at tick i
    world = Log.from_streams(
        [Stream("robot/ee_pose", T, ee, POSE_COLUMNS), Stream("human/wrench", T, wrench, WRENCH_COLUMNS)],
        metadata={"log_id": "ct", "scenario": "cotransport"},
    )
    outputs = Log.from_streams(
        [
            Stream("debug/plan", T, plan, tuple(f"plan[{i}]" for i in range(CHUNK * 3))),
            Stream("debug/future_force", T, future, tuple(f"future_force[{i}]" for i in range(CHUNK * 6))),
        ]
    )
    return Run(RunConfig("afc", 0, 50.0, "closed"), outputs, world)


def test_replans_are_the_ticks_where_the_chunk_changes(run):
    np.testing.assert_array_equal(replans(run.outputs["debug/plan"]), [2, 12, 22, 32])


def test_chunk_strips_start_at_the_end_effector_and_future_force_sits_on_the_chunk(run, tmp_path):
    data = read(run_to_rrd(run, tmp_path / "ct.rrd"))
    plan = data["/world/run/plan"]
    np.testing.assert_array_equal(times(plan), T[[2, 12, 22, 32]])
    strips = [row[0] for row in plan["LineStrips3D:strips"].to_pylist()]
    assert all(len(s) == CHUNK + 1 for s in strips)
    np.testing.assert_allclose(strips[1][0], [0.012, 0.0, 0.8], rtol=1e-6)  # the end effector at tick 12
    np.testing.assert_allclose(strips[1][1:], chunk_at(1), rtol=1e-6)
    arrows = data["/world/run/future_force"]
    origins = np.array(arrows["Arrows3D:origins"].to_pylist()[3])
    vectors = np.array(arrows["Arrows3D:vectors"].to_pylist()[3])
    np.testing.assert_allclose(origins, chunk_at(3), rtol=1e-6)
    np.testing.assert_allclose(vectors[:, 0], (3 + np.arange(CHUNK)) * FORCE_SCALE, rtol=1e-6)
    # the person's force is drawn at the grasp: there is no hand or object pose in this world
    human = data["/world/human/wrench"]
    np.testing.assert_allclose(flat(human, "Arrows3D:origins")[:, 0], 0.001 * np.arange(N_TICKS), atol=1e-7)


def test_predicted_next_frame_force_against_the_measured_one(run, tmp_path):
    data = read(run_to_rrd(run, tmp_path / "ct.rrd"))
    pred = data["/cotransport/force/predicted/fx"]
    np.testing.assert_array_equal(times(pred), T[2:])
    # tick i, j ticks after its re-plan r: row j of that chunk, r + j N
    i = np.arange(2, N_TICKS)
    r, j = (i - 2) // EXECUTE, (i - 2) % EXECUTE
    np.testing.assert_allclose(flat(pred, "Scalars:scalars"), r + j)
    measured = flat(data["/cotransport/force/measured/fx"], "Scalars:scalars")
    np.testing.assert_allclose(measured, 100.0 + np.minimum(i + 1, N_TICKS - 1))  # the next tick's force


def test_blueprint_has_the_force_view_only_for_a_run_with_future_force(run):
    def origins(bp: rrb.Blueprint) -> set[str]:
        from tests.viz.test_viz import _views

        return {str(v.origin) for v in _views(bp.root_container)}

    assert "/cotransport/force" in origins(blueprint_for(run.world, run))
    assert "/cotransport/force" not in origins(blueprint_for(run.world))
    plain = Run(run.config, run.outputs.replace(streams={"debug/plan": run.outputs["debug/plan"]}), run.world)
    assert "/cotransport/force" not in origins(blueprint_for(run.world, plain))
