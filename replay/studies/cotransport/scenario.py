"""Co-transport (issue #8): a person guides a shared tray held by a compliant robot to targets.

The world (tray, robot admittance/impedance, F/T sensor) is ``world``, the synthetic participant
and a trial's plan ``human``, the demonstrator ``teleop``. ``synthesize`` makes one
demonstration (a teleoperator drives the robot with its own intent and a reaction time, and
yields to the person's push) or a trial's plan; ``closed_loop_setup`` gives the world, person
and task that re-simulate a log's trial with ``replay.engine.run_closed_loop`` at
``CONTROL_HZ`` for at most ``MAX_S``.

Demonstration streams: ``human/wrench`` (the person's wrench, the evaluation's truth) and
``robot/wrench`` (the wrist F/T sensor, what a policy reads) at 1 kHz; ``robot/ee_pose``,
``robot/state`` (position and the 6-D rotation representation), ``truth/human_target`` and
``truth/target_index`` at 100 Hz; with ``condition="demo:images"`` also ``camera/top``, a 24x24
top-down image at 15 Hz. The demonstration's loop is the closed loop's (the person decides at
50 Hz, the physics runs at 1 kHz) with the teleoperator as the controller, and its run seed is
``run_seed(...)``: ``run_closed_loop`` with that seed and the ``ct-teleop`` pipeline at the
demonstration's ``metadata["demonstrator"]`` settings reproduces the demonstration.

``partner`` (a dict of ``human.PARTNER_KNOBS`` multipliers) scales the simulated person for a
sensitivity grid; a non-empty one is stored as ``metadata["partner"]`` and read back by
``closed_loop_setup``.
"""

from __future__ import annotations

import numpy as np

from replay import scenarios as registry
from replay.log import Event, Log, Stream
from replay.pipelines.base import Context, Intent

from .human import (  # noqa: F401 - re-exported
    PARTNER_KNOBS,
    STYLES,
    CotransportHuman,
    HumanParams,
    TrialPlan,
    check_partner,
    participant_params,
    plan_trial,
)
from .teleop import LATENCY_S, Teleoperator
from .world import (  # noqa: F401 - the world's names, re-exported
    CAMERA_HZ,
    COLUMNS,
    CONTROL_HZ,
    GRIP_M,
    MAX_S,
    PHYSICS_DT_NS,
    PHYSICS_HZ,
    STATE_COLUMNS,
    STATE_HZ,
    Z_HOLD_M,
    CotransportWorld,
    WorldState,
)

CONDITIONS = ("", "demo", "demo:images", "plan")
IMAGE_SIZE = 24
IMAGE_X = (-0.55, 0.65)  # m: rows of camera/top span x (row 0 nearest the robot) ...
IMAGE_Y = (-0.6, 0.6)  # ... and columns span y (column 0 at y = -0.6 m, the robot's right)
TRAY_HALF_WIDTH_M = 0.08
SPOT_SIGMA_M = 0.035
SPOT_LEVEL = 0.35  # the candidate target spots' brightness (the tray is 1.0)


def run_seed(participant: int, trial: int, seed: int) -> int:
    """The run seed of a demonstration (its sensor noise and tremor)."""
    return (seed * 1000 + participant) * 100_000 + trial


def demonstrator(participant: int, trial: int, seed: int) -> dict[str, float]:
    """The teleoperator's settings of a demonstration: its reaction time drawn per trial."""
    rng = np.random.default_rng([seed, participant, trial, 0x7E1E])
    return {"latency_s": float(rng.uniform(*LATENCY_S))}


def metadata(
    participant: int, trial: int, seed: int, condition: str, partner: dict[str, float] | None = None
) -> dict:
    """A trial's metadata (the log contract's keys, plus the person's parameters, the plan and
    the task description with targets and start in m, world frame; ``partner`` when set)."""
    partner = check_partner(partner)
    params = participant_params(participant, seed, partner)
    plan = plan_trial(params, participant, trial, seed)
    extra: dict = {"partner": partner} if partner else {}
    if condition.startswith("demo"):
        extra["demonstrator"] = demonstrator(participant, trial, seed)
    return extra | {
        "log_id": f"cotransport-p{participant:02d}-t{trial:03d}",
        "scenario": "cotransport",
        "participant": participant,
        "trial": trial,
        "seed": seed,
        "style": params.style,
        "split": "test" if trial % 5 == 0 else "train",
        "condition": condition,
        "human_model": params.to_json(),
        "plan": plan.to_json(),
        "scenario_description": {
            "targets": [[x, y, Z_HOLD_M] for x, y, _ in plan.targets],
            "start": [plan.start[0], plan.start[1], Z_HOLD_M],
            "grip_m": GRIP_M,
            "max_s": MAX_S,
        },
    }


def closed_loop_setup(metadata: dict, seed: int = 0) -> tuple[CotransportWorld, CotransportHuman, dict]:
    """The world, person and task that re-simulate a co-transport log's trial: the participant
    and plan are drawn from the log's participant, trial and synthesis seed (``metadata["seed"]``,
    else ``seed``); the run's noise comes from run_closed_loop's seed."""
    p = int(metadata.get("participant", 1))
    trial = int(metadata.get("trial", 1))
    s = int(metadata.get("seed", seed))
    params = participant_params(p, s, metadata.get("partner") or {})
    plan = plan_trial(params, p, trial, s)
    task = {
        "targets": [[x, y, Z_HOLD_M] for x, y, _ in plan.targets],
        "start": [plan.start[0], plan.start[1], Z_HOLD_M],
        "grip_m": GRIP_M,
        "max_s": MAX_S,
        "objects": {},
    }
    return CotransportWorld(plan), CotransportHuman(params, plan), task


def plan_log(meta: dict) -> Log:
    """The trial's plan only: the start sample of every world stream and the metadata that
    ``closed_loop_setup`` re-simulates from."""
    world, human, task = closed_loop_setup(meta, int(meta.get("seed", 0)))
    ctx = Context(task, meta, np.random.default_rng(0), int(round(1e9 / CONTROL_HZ)))
    obs = world.observe(world.reset(ctx))
    t = np.array([obs.t_ns])
    streams = [Stream(k, t, v[None, :], *COLUMNS[k]) for k, v in sorted(obs.values.items())]
    return Log.from_streams(streams, [Event(obs.t_ns, "trial_start", {})], metadata=meta)


def render_top(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Top-down images (F, 576) in [0, 1]: the tray (a bright bar from the grasp point
    ``GRIP_M`` along its heading) over dim Gaussian spots at the candidate targets (K, 2)."""
    res_x = (IMAGE_X[1] - IMAGE_X[0]) / IMAGE_SIZE
    res_y = (IMAGE_Y[1] - IMAGE_Y[0]) / IMAGE_SIZE
    px = IMAGE_X[0] + (np.arange(IMAGE_SIZE) + 0.5) * res_x
    py = IMAGE_Y[0] + (np.arange(IMAGE_SIZE) + 0.5) * res_y
    gx, gy = (a.reshape(-1) for a in np.meshgrid(px, py, indexing="ij"))  # row-major: rows are x
    d2 = (gx[None, :] - targets[:, :1]) ** 2 + (gy[None, :] - targets[:, 1:2]) ** 2
    spots = SPOT_LEVEL * np.exp(-0.5 * d2 / SPOT_SIGMA_M**2).max(axis=0)
    ux, uy = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    rx, ry = gx[None, :] - x[:, None], gy[None, :] - y[:, None]
    along = np.clip(rx * ux + ry * uy, 0.0, GRIP_M)
    dist = np.hypot(rx - along * ux, ry - along * uy)
    tray = np.clip((TRAY_HALF_WIDTH_M - dist) / res_x + 0.5, 0.0, 1.0)  # anti-aliased edge
    return np.maximum(tray, spots[None, :])


def synthesize(
    participant: int = 1,
    trial: int = 1,
    seed: int = 0,
    condition: str = "",
    partner: dict[str, float] | None = None,
) -> Log:
    """One co-transport trial as a log (``condition``: "" or "demo", "demo:images", "plan";
    ``partner``: knob multipliers of the simulated person, see ``PARTNER_KNOBS``)."""
    cond = condition.strip()
    if cond not in CONDITIONS:
        raise ValueError(f"unknown cotransport condition {condition!r}; known: demo, demo:images, plan")
    meta = metadata(participant, trial, seed, cond or "demo", partner)
    meta["condition"] = cond
    if cond == "plan":
        return plan_log(meta)
    world, human, task = closed_loop_setup(meta, seed)
    dt = int(round(1e9 / CONTROL_HZ))
    ctx = Context(task, meta, np.random.default_rng(run_seed(participant, trial, seed)), dt)
    state = world.reset(ctx)
    human.reset(ctx)
    teleop = Teleoperator(**meta["demonstrator"])
    teleop.reset(ctx)
    s0 = state
    rows: list[tuple] = [(*s0.wrench, *s0.ft, s0.x, s0.y, s0.z, s0.yaw, float(s0.index))]
    while True:
        obs = world.observe(state)
        action = human.act(state.t_ns, obs)
        if world.done(state):
            break
        command = teleop.command(state.t_ns, obs, Intent())
        state = world.advance(state, command, action, dt, rows)
    a = np.array(rows)
    n = len(a)
    t_fast = s0.t_ns + np.arange(n, dtype=np.int64) * PHYSICS_DT_NS
    slow = np.arange(0, n, int(round(PHYSICS_HZ / STATE_HZ)))
    x, y, z, yaw = a[slow, 12], a[slow, 13], a[slow, 14], a[slow, 15]
    c, s = np.cos(yaw), np.sin(yaw)
    zeros = np.zeros_like(x)
    pose = np.column_stack([x, y, z, zeros, zeros, np.sin(0.5 * yaw), np.cos(0.5 * yaw)])
    rot = np.column_stack([x, y, z, c, s, zeros, -s, c, zeros])
    idx = a[slow, 16].astype(int)
    targets = np.array(task["targets"])
    t_slow = t_fast[slow]
    streams = [
        Stream("human/wrench", t_fast, a[:, :6], *COLUMNS["human/wrench"]),
        Stream("robot/wrench", t_fast, a[:, 6:12], *COLUMNS["robot/wrench"]),
        Stream("robot/ee_pose", t_slow, pose, *COLUMNS["robot/ee_pose"]),
        Stream("robot/state", t_slow, rot, *COLUMNS["robot/state"]),
        Stream("truth/human_target", t_slow, targets[idx], *COLUMNS["truth/human_target"]),
        Stream("truth/target_index", t_slow, idx.astype(float), *COLUMNS["truth/target_index"]),
    ]
    if cond == "demo:images":
        span = int(t_fast[-1] - t_fast[0])
        k = np.arange(int(span * CAMERA_HZ // 1e9) + 1)
        t_cam = s0.t_ns + np.round(k * (1e9 / CAMERA_HZ)).astype(np.int64)
        row = (t_cam - s0.t_ns) // PHYSICS_DT_NS  # the latest 1 kHz state at each frame
        img = render_top(a[row, 12], a[row, 13], a[row, 15], targets[:, :2])
        cols = tuple(f"px[{i}]" for i in range(IMAGE_SIZE * IMAGE_SIZE))
        streams.append(Stream("camera/top", t_cam, img, cols, ("1",) * len(cols), "camera_top"))
    return Log.from_streams(streams, world.events(state), metadata=meta)


__all__ = [
    "CotransportHuman",
    "CotransportWorld",
    "closed_loop_setup",
    "plan_log",
    "render_top",
    "run_seed",
    "synthesize",
]


#: the scenario as the registry knows it (entry point ``hrc_replay.scenarios``, name "cotransport")
SCENARIO = registry.Scenario(
    "cotransport",
    "a person guides a 1 m tray held by a compliant robot to changing targets by force (issue #8)",
    synthesize,
    closed_loop_setup,
    rate_hz=CONTROL_HZ,
    max_s=MAX_S,
    partner=dict(PARTNER_KNOBS),
    fit_partner="replay.studies.cotransport.fit:fit",  # imported when first used
    hand_over="replay.studies.cotransport.handover:hand_over",
    # the replay fidelity's streams: the grasp point's position (m) and the person's force (N)
    fidelity={"robot/ee_pose": 3, "human/wrench": 3},
    # the demonstrations' robot: each log's own teleoperator, at the settings its metadata stores
    recorded_pipeline="replay.studies.cotransport.handover:demonstrator",
)
