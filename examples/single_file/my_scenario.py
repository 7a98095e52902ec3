"""A scenario of one's own: the reaching task with five objects in an arc, controlled at 50 Hz.

It reuses the built-in reaching task's synthesis, closed loop, partner fit and hand-over
(``replay.studies.reaching``) with other objects; a scenario of your own may bring its own world
and human model instead.
``replay synth examples/single_file/my_scenario.py:scenario --out out/logs-wide`` writes its logs.
"""

from replay.scenarios import Scenario
from replay.studies.reaching import fit as reaching_fit
from replay.studies.reaching import handover as reaching_handover
from replay.studies.reaching import scenario as reaching

NAME = "reaching-wide"
OBJECTS = {  # m, world frame: a shallow arc across the table, bowed toward the robot
    "A": (-0.25, -0.10, 0.05),
    "B": (-0.15, 0.05, 0.05),
    "C": (0.0, 0.10, 0.05),
    "D": (0.15, 0.05, 0.05),
    "E": (0.25, -0.10, 0.05),
}


def synthesize(participant=1, trial=1, seed=0, condition="", partner=None):
    """One trial of the reaching task among the five objects, named as this scenario's; ``partner``
    sets the reaching person's knobs (``speed``, ``yield_distance``) for a study's sensitivity grid."""
    log = reaching.synthesize(participant, trial, seed, condition, objects=OBJECTS, partner=partner)
    log_id = f"{NAME}-p{participant:02d}-t{trial:03d}"
    return log.replace(metadata={**log.metadata, "scenario": NAME, "log_id": log_id})


scenario = Scenario(
    NAME,
    "the reaching task with five objects in an arc, 50 Hz",
    synthesize,
    reaching.closed_loop_setup,  # world and participant from the log's metadata (its objects)
    rate_hz=50.0,
    max_s=10.0,
    partner=reaching.PARTNER,  # the knobs a study's [sensitivity] grid may set
    fit_partner=reaching_fit.fit,  # replay fit-partner: the person fitted to recorded trials
    hand_over=reaching_handover.hand_over,  # replay run --closed-loop --from S: the world rebuilt from a log
    fidelity={"hand/pose": 3},  # replay fidelity: the hand's path compared with the recording (m)
    recorded_pipeline="still",  # the robot of its synthesised trials: none moved
)
