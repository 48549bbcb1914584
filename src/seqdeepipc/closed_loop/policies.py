"""The policies a closed-loop episode can run: the exported network through the onboard runtime, and
the two calibration baselines (an oracle that knows the world, a zero command that never moves).

A policy sees one :class:`Observation` per control period and returns the joystick
``[lx, ly, rx, ry]`` in [-1, 1] (negative lx / rx = left, the Go2 convention of the dataset).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from seqdeepipc.closed_loop.scenario import Scenario
from seqdeepipc.errors import InputError
from seqdeepipc.synthetic import RobotState, Teleoperator

JOYSTICK = ("lx", "ly", "rx", "ry")


@dataclass
class Observation:
    """What the robot senses at one control step, plus the truth the baselines are allowed to read.

    ``rgb`` H x W x 3 uint8 RGB and ``xyz`` H x W x 3 ZED cloud (x forward, y left, z up; None when the
    policy reads no camera); ``gnss_fix`` (lat, lon) degrees; ``speed_mps`` the true ground speed.
    ``state`` (the true pose and velocities) and ``walker_clock`` (where the people are) are privileged:
    only the oracle reads them.
    """

    time_s: float
    rgb: np.ndarray | None
    xyz: np.ndarray | None
    gnss_fix: tuple[float, float] | None
    speed_mps: float
    state: RobotState
    walker_clock: np.ndarray | float = 0.0


@runtime_checkable
class Policy(Protocol):
    """``reset`` at the start of every episode, then ``step`` once per control period.

    ``uses_camera``: whether ``step`` reads ``rgb`` / ``xyz`` (the loop renders only then, or when it
    records pictures). ``engaged``: False while the policy cannot act yet (the runtime warming up); the
    loop may let the oracle walk until it engages. ``info``: what the last step produced, for pictures.
    """

    name: str
    uses_camera: bool
    engaged: bool
    info: dict

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None: ...

    def step(self, obs: Observation) -> np.ndarray: ...


class ZeroPolicy:
    """The floor: always the zero command."""

    name = "zero"
    uses_camera = False

    def __init__(self) -> None:
        self.engaged = True
        self.info: dict = {}

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.info = {}

    def step(self, obs: Observation) -> np.ndarray:
        return np.zeros(4)


class ScriptedPolicy:
    """A fixed joystick sequence (the last entry repeats), for scripted tests and demonstrations."""

    name = "scripted"
    uses_camera = False

    def __init__(self, joysticks: Sequence[Sequence[float]]) -> None:
        self.joysticks = np.asarray(joysticks, dtype=float).reshape(-1, 4)
        if not len(self.joysticks):
            raise ValueError("ScriptedPolicy: needs at least one joystick [lx, ly, rx, ry]")
        self.engaged = True
        self.info: dict = {}
        self._k = 0

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self._k = 0

    def step(self, obs: Observation) -> np.ndarray:
        joy = self.joysticks[min(self._k, len(self.joysticks) - 1)]
        self._k += 1
        return joy.copy()


class OraclePolicy:
    """The ceiling: the synthetic teleoperator's intended command, noise-free and without reaction delay.

    Pure pursuit on the true route with the true pose, the operator's speed profile (slower in turns,
    on grass, near the goal) and his obstacle avoidance, which sees every obstacle and person in the
    world. It drives the same kinematic Go2 as every policy.
    """

    name = "oracle"
    uses_camera = False

    def __init__(self, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError(f"OraclePolicy: period_s must be > 0, got {period_s}")
        self.period_s = float(period_s)
        self.engaged = True
        self.info: dict = {}
        self._operator: Teleoperator | None = None

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        cfg = scenario.config
        self._operator = Teleoperator(
            scenario.world, scenario.route, cfg.teleop, cfg.kinematics, rng, self.period_s
        )
        self.info = {}

    def step(self, obs: Observation) -> np.ndarray:
        if self._operator is None:
            raise RuntimeError("OraclePolicy.step before reset")
        joy = self._operator.raw_command(obs.state, obs.walker_clock)
        self.info = {"progress_m": float(self._operator.s), "offset_m": float(self._operator.offset)}
        return np.clip(joy, -1.0, 1.0)


class RuntimePolicy:
    """The exported network driven through the onboard runtime (``seqdeepipc.runtime.Navigator``).

    The artifact is loaded once (``Navigator.from_artifact``); each episode resets the navigator and
    gives it the route's route file. ``speed_input="gnss"`` lets the runtime derive speed from the
    fixes as the training data did; ``"truth"`` passes the true ground speed.
    """

    uses_camera = True

    def __init__(self, artifact: str | Path, speed_input: str = "gnss", device: str = "cpu") -> None:
        from seqdeepipc.runtime import Navigator

        if speed_input not in ("gnss", "truth"):
            raise InputError(f"speed_input must be 'gnss' or 'truth', got {speed_input!r}")
        self.navigator = Navigator.from_artifact(artifact, None, device=device)
        manifest = self.navigator.manifest
        self.manifest = manifest
        self.name = str(manifest.get("name") or manifest["model"])
        self.speed_input = speed_input
        self._joy_index = joystick_indices(manifest, str(artifact))
        self.engaged = False
        self.info: dict = {}

    @property
    def frame_rate_hz(self) -> float:
        return float(self.manifest["timing"]["frame_rate_hz"])

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        from seqdeepipc.runtime import read_route_file

        if scenario.route_file is None:
            raise ValueError(f"route {scenario.name}: no route file (Scenario.write_route_file first)")
        self.navigator.reset()
        self.navigator.set_route(*read_route_file(scenario.route_file))
        self.engaged = False
        self.info = {}

    def step(self, obs: Observation) -> np.ndarray:
        nav = self.navigator
        speed = obs.speed_mps if self.speed_input == "truth" else None
        xyz = obs.xyz if nav.reads_cloud else None
        control, diag = nav.step(obs.rgb, xyz, obs.gnss_fix, speed, obs.time_s)
        self.engaged = diag.get("fallback") is None
        joy = np.zeros(4)
        joy[self._joy_index] = np.asarray(control, dtype=float)
        self.info = runtime_info(diag)
        return np.clip(joy, -1.0, 1.0)


def joystick_indices(manifest: dict, where: str) -> list[int]:
    """Joystick slot of each control channel, from the manifest's ``control.recorded_channels``."""
    recorded = (manifest.get("control") or {}).get("recorded_channels")
    if not recorded or any(c not in JOYSTICK for c in recorded):
        raise InputError(
            f"{where}: manifest field control.recorded_channels is {recorded!r}; expected joystick channels "
            f"from {JOYSTICK} (one per control channel)"
        )
    return [JOYSTICK.index(c) for c in recorded]


def runtime_info(diag: dict) -> dict:
    """Waypoints, route points, command and the BEV class map (argmax of the current frame) of a step."""
    outputs = diag.get("outputs") or {}
    info: dict[str, Any] = {"fallback": diag.get("fallback"), "command": diag.get("command")}
    if diag.get("route_points") is not None:
        info["route_points"] = np.asarray(diag["route_points"], dtype=float)
    if "waypoints" in outputs:
        info["waypoints"] = outputs["waypoints"][0].detach().numpy().astype(float)
    if "bev" in outputs:
        info["bev"] = outputs["bev"][0, -1].argmax(0).detach().numpy().astype(np.uint8)
    if "control" in outputs:
        info["u_mlp"] = outputs["control"][0].detach().numpy().astype(float)
    return info


def make_policy(
    kind: str, period_s: float, artifact: str | Path | None = None, speed_input: str = "gnss"
) -> Policy:
    """``kind`` = "artifact" (needs ``artifact``), "oracle" or "zero"."""
    if kind == "oracle":
        return OraclePolicy(period_s)
    if kind == "zero":
        return ZeroPolicy()
    if kind == "artifact":
        if not artifact:
            raise InputError(
                "policy=artifact needs artifact=<folder, .ts or manifest.json of an exported network>"
            )
        return RuntimePolicy(artifact, speed_input)
    raise InputError(f"policy must be one of artifact, oracle, zero; got {kind!r}")


__all__ = [
    "JOYSTICK",
    "Observation",
    "OraclePolicy",
    "Policy",
    "RuntimePolicy",
    "ScriptedPolicy",
    "ZeroPolicy",
    "joystick_indices",
    "make_policy",
    "runtime_info",
]
