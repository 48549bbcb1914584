"""One closed-loop episode: the policy walks the kinematic Go2 along a route of the synthetic world.

Every control period (one frame period, 1 / ``frame_rate_hz``) the world renders the camera frame and
point cloud at the robot's current pose, gait bob / pitch / roll included, the GNSS model produces a fix
(noise, float episodes, multipath near tall buildings), the policy returns a joystick, and the Go2
kinematics (command lag, acceleration and velocity limits) move the robot for one period in
``control_rate_hz`` ticks with that joystick held. After every tick the episode checks, in this order:
collision, leaving the walkable area, straying off the route, reaching the goal. It ends on the goal,
on a timeout, or on the first infraction that ends walks (every kind; collisions only while
``end_on_collision``).

The runtime cannot tell its heading before the robot has moved (heading comes from GNSS fixes), and
its first decision comes ``warmup_s`` after the start, as the first training window of a route comes
after that much human driving. With ``handover="oracle"`` the oracle walks until the policy engages
(at most ``handover_max_s``), like the operator who starts the robot; the time and distance it walked
are reported per episode. ``handover="none"`` starts the policy from rest.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from seqdeepipc.closed_loop.infractions import (
    GROUND,
    KINDS,
    Infraction,
    WalkableArea,
    class_name,
    collided_classes,
    collision_kind,
)
from seqdeepipc.closed_loop.policies import Observation, OraclePolicy, Policy
from seqdeepipc.closed_loop.scenario import Scenario
from seqdeepipc.data import layout
from seqdeepipc.errors import InputError
from seqdeepipc.synthetic import Footprint, Gait, Go2Kinematics, mounted_camera_pose
from seqdeepipc.synthetic.realism import ExposureWander, RealismConfig, SensorRealism
from seqdeepipc.synthetic.robot import start_state
from seqdeepipc.synthetic.world import Crowd

OUTCOMES = ("goal", "timeout", "collision", "off_walkable", "off_route")
HANDOVERS = ("oracle", "none")
# Sub-seeds of an episode's random streams; "closed_loop" keeps them apart from the generator's streams.
STREAMS = ("gait", "gnss", "render", "policy", "handover")
_STREAM_TAG = 0xC105ED
# With end_on_collision off, touching again within this long after the last contact is the same collision
# (a body pushed against a wall touches and frees itself tick after tick).
CONTACT_GAP_S = 1.0


@dataclass(frozen=True)
class EpisodeConfig:
    """When an episode ends and what it counts.

    Args:
        goal_radius_m: the walk succeeds within this distance of the last route point.
        max_route_deviation_m: farther than this from the route ends the walk (``off_route``).
        timeout_speed_mps, timeout_margin_s: time limit = route length / speed + margin.
        end_on_collision: a collision ends the walk (else the move is refused; contacts closer than
            ``CONTACT_GAP_S`` in time count once).
        walkable_ground: ground classes the robot may walk on (``road``, ``sidewalk``, ``terrain``).
        handover: ``"oracle"`` walks until the policy engages (see the module docstring), ``"none"``.
        handover_max_s: the longest handover; after it the policy's command (zero while not engaged) rules.
        sensor_noise: camera, depth and exposure noise and the camera realism effects the dataset's
            config enables (GNSS noise, float and outages are always as in the dataset).
    """

    goal_radius_m: float = 1.5
    max_route_deviation_m: float = 4.0
    timeout_speed_mps: float = 0.3
    timeout_margin_s: float = 15.0
    end_on_collision: bool = True
    walkable_ground: tuple[str, ...] = ("road", "sidewalk", "terrain")
    handover: str = "oracle"
    handover_max_s: float = 10.0
    sensor_noise: bool = True

    def __post_init__(self) -> None:
        positive = {
            k: getattr(self, k) for k in ("goal_radius_m", "max_route_deviation_m", "timeout_speed_mps")
        }
        bad = {k: v for k, v in positive.items() if not float(v) > 0}
        if bad or not self.timeout_margin_s >= 0 or not self.handover_max_s >= 0:
            raise InputError(
                f"episode: goal_radius_m, max_route_deviation_m, timeout_speed_mps must be > 0 {bad or ''}, "
                f"timeout_margin_s, handover_max_s >= 0 (got {self.timeout_margin_s}, {self.handover_max_s})"
            )
        if self.handover not in HANDOVERS:
            raise InputError(f"episode.handover must be one of {HANDOVERS}, got {self.handover!r}")
        object.__setattr__(self, "walkable_ground", tuple(self.walkable_ground))
        unknown = [g for g in self.walkable_ground if g not in GROUND]
        if unknown or not self.walkable_ground:
            raise InputError(
                f"episode.walkable_ground: expected a subset of {sorted(GROUND)}, got {unknown or '[]'}"
            )

    def time_limit_s(self, route_length_m: float) -> float:
        return float(route_length_m) / self.timeout_speed_mps + self.timeout_margin_s

    def as_dict(self) -> dict:
        d = asdict(self)
        d["walkable_ground"] = list(self.walkable_ground)
        return d


@dataclass
class EpisodeResult:
    """What happened on one walk.

    ``path`` / ``deviation``: the robot's position (world metres) and its distance from the route at the
    start and after every kinematic tick; ``trace``: per control step ``time_s``, ``x``, ``y``, ``yaw``,
    ``speed_mps``, ``joystick`` (N x 4), ``engaged`` and ``handover`` (who walked); ``frames``: the
    recorded camera frames and policy outputs (only with ``record=True``).
    """

    scenario: str
    split: str
    index: int
    repeat: int
    seed: int
    policy: str
    outcome: str
    route_length_m: float
    time_s: float
    steps: int
    progress_m: float
    path: np.ndarray
    deviation: np.ndarray
    infractions: list[Infraction]
    trace: dict[str, np.ndarray]
    handover_s: float = 0.0
    handover_m: float = 0.0
    frames: list[dict] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.outcome == "goal"

    @property
    def completion_pct(self) -> float:
        if self.success:
            return 100.0
        return float(min(100.0, 100.0 * self.progress_m / self.route_length_m))

    @property
    def distance_m(self) -> float:
        return float(np.hypot(*np.diff(self.path, axis=0).T).sum()) if len(self.path) > 1 else 0.0

    def counts(self) -> dict[str, int]:
        return {k: sum(i.kind == k for i in self.infractions) for k in KINDS}


def episode_streams(seed: int, split: str, index: int, repeat: int) -> dict[str, np.random.Generator]:
    """Independent random streams of one episode, a function of (seed, split, route index, repeat) only."""
    ss = np.random.SeedSequence([int(seed), layout.SPLITS.index(split), int(index), int(repeat), _STREAM_TAG])
    return {n: np.random.default_rng(c) for n, c in zip(STREAMS, ss.spawn(len(STREAMS)))}


def _severity(kind: str) -> int:
    return ("collision_person", "collision_vehicle", "collision_static").index(kind)


def run_episode(
    scenario: Scenario,
    policy: Policy,
    cfg: EpisodeConfig | None = None,
    seed: int = 0,
    repeat: int = 0,
    record: bool = False,
    render: bool | None = None,
    max_steps: int | None = None,
) -> EpisodeResult:
    """Walk ``scenario`` with ``policy``; see the module docstring.

    ``render``: None renders when the policy reads the camera or ``record`` is set; True / False force it.
    ``max_steps`` caps the control steps below the time limit (benchmarks).
    """
    cfg = cfg or EpisodeConfig()
    syn = scenario.config
    period = 1.0 / float(syn.frame_rate_hz)
    ticks = syn.substeps()
    dt = period / ticks
    world, route = scenario.world, scenario.route
    streams = episode_streams(seed, scenario.split, scenario.index, repeat)
    kinematics = Go2Kinematics(syn.kinematics)
    gait = Gait(syn.gait, streams["gait"])
    realism_seed = np.random.SeedSequence(
        [int(seed), layout.SPLITS.index(scenario.split), int(scenario.index), int(repeat), _STREAM_TAG, 1]
    )
    gnss = syn.gnss_model(streams["gnss"], scenario.plane, world, realism_seed)
    crowd = Crowd(world.walkers, syn.crowd)
    area = WalkableArea(world, scenario.bounds, cfg.walkable_ground)
    state = start_state(route)
    policy.reset(scenario, streams["policy"])
    helper = None
    if cfg.handover == "oracle":
        helper = OraclePolicy(period)
        helper.reset(scenario, streams["handover"])
    handed_over = helper is None
    do_render = (policy.uses_camera or record) if render is None else bool(render)
    limit = int(math.ceil(cfg.time_limit_s(route.length) / period - 1e-9))
    if max_steps is not None:
        limit = min(limit, int(max_steps))
    render_rng = streams["render"] if cfg.sensor_noise else None
    wander = ExposureWander(syn.exposure_jitter, syn.exposure_tau_s, syn.frame_rate_hz, streams["render"])
    realism = SensorRealism(
        syn.realism if cfg.sensor_noise else RealismConfig.off(), syn.frame_rate_hz, realism_seed
    )
    goal = route.points[-1]

    path = [(state.x, state.y)]
    deviation = [float(route.distance([[state.x, state.y]])[0])]
    rows: dict[str, list] = {
        k: [] for k in ("time_s", "x", "y", "yaw", "speed_mps", "joystick", "engaged", "handover")
    }
    infractions: list[Infraction] = []
    frames: list[dict] = []
    progress, last_contact, outcome = 0.0, -math.inf, "timeout"
    time_s, handover_s, handover_m = limit * period, 0.0, 0.0
    steps = 0
    for k in range(limit):
        t = k * period
        bob, pitch, roll = gait.offsets()
        rgb = xyz = None
        if do_render:
            exposure = wander.step() if render_rng is not None else 1.0
            pose = mounted_camera_pose(syn.camera, state.x, state.y, state.yaw, bob, pitch, roll)
            rgb, xyz, _ = realism.capture(
                world,
                scenario.camera,
                pose,
                crowd.clock,
                render_rng,
                exposure,
                state.yaw_rate,
                gait.rates()[0],
            )
        fix = gnss.measure(t, state.x, state.y)
        speed = math.hypot(state.v_forward, state.v_left)
        obs = Observation(t, rgb, xyz, fix, speed, state, crowd.clock.copy())
        joy = np.asarray(policy.step(obs), dtype=float).reshape(-1)
        if joy.shape != (4,) or not np.isfinite(joy).all():
            raise ValueError(
                f"policy {policy.name}: step must return a finite joystick [lx, ly, rx, ry], got {joy}"
            )
        by_helper = False
        if not handed_over:
            if policy.engaged or t >= cfg.handover_max_s:
                handed_over = True
            else:
                joy, by_helper = np.asarray(helper.step(obs), dtype=float), True
        joy = np.clip(joy, -1.0, 1.0)
        steps += 1
        now = {"time_s": t, "x": state.x, "y": state.y, "yaw": state.yaw, "speed_mps": speed, "joystick": joy,
               "engaged": bool(policy.engaged), "handover": by_helper}  # fmt: skip
        for key, value in now.items():
            rows[key].append(value)
        if record:
            frames.append({"time_s": t, "rgb": rgb, "joystick": joy, "handover": by_helper,
                           "pose": (state.x, state.y, state.yaw), "info": dict(policy.info)})  # fmt: skip
        start_xy = np.array([state.x, state.y])
        for j in range(ticks):
            tick = t + (j + 1) * dt
            nxt = kinematics.step(state, joy, dt)
            crowd.step(dt, (nxt.x, nxt.y))
            hits = collided_classes(world, Footprint(nxt.x, nxt.y, nxt.yaw), crowd.clock)
            if hits:
                kinds = sorted((collision_kind(c) for c in hits), key=_severity)
                if tick - last_contact > CONTACT_GAP_S:
                    names = "+".join(class_name(c) for c in hits)
                    infractions.append(Infraction(kinds[0], tick, nxt.x, nxt.y, names))
                last_contact = tick
                if cfg.end_on_collision:
                    state, outcome = nxt, "collision"
                else:  # the body is stopped by the obstacle
                    state = replace(state, v_forward=0.0, v_left=0.0, yaw_rate=0.0)
            else:
                state = nxt
            on_grass = bool(world.on_rough(state.x, state.y))
            gait.step(dt, math.hypot(state.v_forward, state.v_left), state.yaw_rate, on_grass)
            xy = np.array([state.x, state.y])
            path.append((state.x, state.y))
            dev = float(route.distance(xy[None])[0])
            deviation.append(dev)
            progress = max(progress, route.project(xy, progress - 1.0, progress + 3.0))
            if outcome == "timeout":
                why = area.why_not(state.x, state.y, crowd.clock)
                if why is not None:
                    infractions.append(Infraction("off_walkable", tick, state.x, state.y, why))
                    outcome = "off_walkable"
                elif dev > cfg.max_route_deviation_m:
                    infractions.append(Infraction("off_route", tick, state.x, state.y, f"{dev:.2f} m"))
                    outcome = "off_route"
                elif float(np.hypot(*(xy - goal))) <= cfg.goal_radius_m:
                    outcome = "goal"
            if outcome != "timeout":
                time_s = tick
                break
        if by_helper:
            handover_s += period if outcome == "timeout" else time_s - t
            handover_m += float(np.hypot(*(np.array([state.x, state.y]) - start_xy)))
        if outcome != "timeout":
            break
    trace = {
        k: np.asarray(v, dtype=float if k not in ("engaged", "handover") else bool) for k, v in rows.items()
    }
    trace["joystick"] = trace["joystick"].reshape(-1, 4)
    return EpisodeResult(
        scenario=scenario.name,
        split=scenario.split,
        index=scenario.index,
        repeat=int(repeat),
        seed=int(seed),
        policy=policy.name,
        outcome=outcome,
        route_length_m=float(route.length),
        time_s=float(time_s),
        steps=steps,
        progress_m=float(progress),
        path=np.asarray(path, dtype=float),
        deviation=np.asarray(deviation, dtype=float),
        infractions=infractions,
        trace=trace,
        handover_s=float(handover_s),
        handover_m=float(handover_m),
        frames=frames,
    )
