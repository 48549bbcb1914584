"""seqdeepipc.closed_loop: the exported policy walks the robot through the synthetic world.

``python -m seqdeepipc.closed_loop artifact=<exported artifact> [routes=test] [episodes=N] [seed=S]``;
``policy=oracle`` / ``policy=zero`` give the ceiling and the floor. See docs/closed_loop.md.
"""

from seqdeepipc.closed_loop.episode import EpisodeConfig, EpisodeResult, episode_streams, run_episode
from seqdeepipc.closed_loop.infractions import DEFAULT_PENALTIES, KINDS, Infraction
from seqdeepipc.closed_loop.policies import (
    Observation,
    OraclePolicy,
    Policy,
    RuntimePolicy,
    ScriptedPolicy,
    ZeroPolicy,
    make_policy,
)
from seqdeepipc.closed_loop.run import ClosedLoopRun, closed_loop_steps_per_second, evaluate, log_to_mlflow
from seqdeepipc.closed_loop.scenario import Scenario, dataset_scenarios, fresh_scenarios, scenario_from_world
from seqdeepipc.closed_loop.scoring import aggregate, episode_row, episode_score

__all__ = [
    "DEFAULT_PENALTIES",
    "KINDS",
    "ClosedLoopRun",
    "EpisodeConfig",
    "EpisodeResult",
    "Infraction",
    "Observation",
    "OraclePolicy",
    "Policy",
    "RuntimePolicy",
    "Scenario",
    "ScriptedPolicy",
    "ZeroPolicy",
    "aggregate",
    "closed_loop_steps_per_second",
    "dataset_scenarios",
    "episode_row",
    "episode_score",
    "episode_streams",
    "evaluate",
    "fresh_scenarios",
    "log_to_mlflow",
    "make_policy",
    "run_episode",
    "scenario_from_world",
]
