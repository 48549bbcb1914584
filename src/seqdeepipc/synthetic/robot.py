"""The Unitree Go2 of the synthetic world: kinematics, trotting gait and a human teleoperator.

Joystick ``[lx, ly, rx, ry]`` in [-1, 1]: lx strafe, ly forward, rx yaw, ry unused; negative lx / rx
mean LEFT. World frame: x east, y north, yaw counter-clockwise from east.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from seqdeepipc.synthetic.routes import RoutePath
from seqdeepipc.synthetic.scene import BOX, Primitives
from seqdeepipc.synthetic.world import World


def wrap_angle(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


# ------------------------------------------------------------------------------------------ kinematics
@dataclass(frozen=True)
class KinematicsConfig:
    """Velocity and acceleration limits and the command lag of the Go2's walking controller."""

    v_forward_max_mps: float = 1.5
    v_backward_max_mps: float = 0.5
    v_lateral_max_mps: float = 0.6
    yaw_rate_max_rps: float = 1.0
    a_forward_max_mps2: float = 1.0
    a_lateral_max_mps2: float = 1.0
    yaw_accel_max_rps2: float = 3.0
    command_lag_s: float = 0.15  # first-order lag between joystick and velocity command


@dataclass(frozen=True)
class RobotState:
    """Pose (world) and body-frame velocities; ``cmd_*`` hold the lagged velocity commands."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    v_forward: float = 0.0
    v_left: float = 0.0
    yaw_rate: float = 0.0
    cmd_forward: float = 0.0
    cmd_left: float = 0.0
    cmd_yaw: float = 0.0


class Go2Kinematics:
    """``step(state, joystick, dt) -> state``: lag, then acceleration limits, then velocity limits."""

    def __init__(self, cfg: KinematicsConfig | None = None) -> None:
        self.cfg = cfg or KinematicsConfig()

    def joystick_to_velocity(self, joystick) -> tuple[float, float, float]:
        """(forward m/s, left m/s, yaw rate rad/s CCW) requested by a joystick [lx, ly, rx, ry]."""
        c = self.cfg
        lx, ly, rx = (float(np.clip(v, -1.0, 1.0)) for v in np.asarray(joystick, dtype=float)[:3])
        fwd = ly * (c.v_forward_max_mps if ly >= 0 else c.v_backward_max_mps)
        return fwd, -lx * c.v_lateral_max_mps, -rx * c.yaw_rate_max_rps

    def step(self, state: RobotState, joystick, dt: float) -> RobotState:
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        c = self.cfg
        tf, tl, tw = self.joystick_to_velocity(joystick)
        k = 1.0 - math.exp(-dt / c.command_lag_s) if c.command_lag_s > 0 else 1.0
        cf = state.cmd_forward + (tf - state.cmd_forward) * k
        cl = state.cmd_left + (tl - state.cmd_left) * k
        cw = state.cmd_yaw + (tw - state.cmd_yaw) * k

        def ramp(v, target, a_max, lo, hi):
            v = v + float(np.clip(target - v, -a_max * dt, a_max * dt))
            return float(np.clip(v, lo, hi))

        vf = ramp(state.v_forward, cf, c.a_forward_max_mps2, -c.v_backward_max_mps, c.v_forward_max_mps)
        vl = ramp(state.v_left, cl, c.a_lateral_max_mps2, -c.v_lateral_max_mps, c.v_lateral_max_mps)
        w = ramp(state.yaw_rate, cw, c.yaw_accel_max_rps2, -c.yaw_rate_max_rps, c.yaw_rate_max_rps)
        mid = state.yaw + 0.5 * w * dt  # midpoint heading for the translation
        cs, sn = math.cos(mid), math.sin(mid)
        return RobotState(
            x=state.x + (cs * vf - sn * vl) * dt,
            y=state.y + (sn * vf + cs * vl) * dt,
            yaw=float(wrap_angle(state.yaw + w * dt)),
            v_forward=vf,
            v_left=vl,
            yaw_rate=w,
            cmd_forward=cf,
            cmd_left=cl,
            cmd_yaw=cw,
        )


# ------------------------------------------------------------------------------------------ gait
@dataclass(frozen=True)
class GaitConfig:
    """Trotting gait body oscillation; each route draws its values from these ranges."""

    step_frequency_hz: tuple[float, float] = (2.0, 3.0)
    pitch_amplitude_deg: tuple[float, float] = (1.0, 3.0)
    roll_amplitude_deg: tuple[float, float] = (1.0, 2.0)
    bob_amplitude_m: tuple[float, float] = (0.01, 0.02)
    grass_multiplier: float = 3.0  # on terrain (grass) the body shakes this many times more
    amplitude_jitter: float = 0.3  # step-to-step amplitude variation, as a fraction below the peak
    jitter_tau_s: float = 0.4
    full_motion_speed_mps: float = 0.3  # below this speed (or yaw rate x 0.3 m) the gait fades out
    terrain_tau_s: float = 0.5  # how fast the shaking changes at a surface transition


class Gait:
    """Body bob / pitch / roll of a trot: bob and pitch at the step frequency, roll at half of it."""

    def __init__(self, cfg: GaitConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.freq = rng.uniform(*cfg.step_frequency_hz)
        self.amp = np.array(
            [
                rng.uniform(*cfg.bob_amplitude_m),
                math.radians(rng.uniform(*cfg.pitch_amplitude_deg)),
                math.radians(rng.uniform(*cfg.roll_amplitude_deg)),
            ]
        )
        self.phase_offset = rng.uniform(0.0, 2 * math.pi, 3)
        self.phase = 0.0
        self.activity = 0.0
        self.terrain = 1.0
        self._jitter = np.zeros(3)

    def step(self, dt: float, speed: float, yaw_rate: float, on_grass: bool) -> None:
        c = self.cfg
        motion = min(1.0, (abs(speed) + 0.3 * abs(yaw_rate)) / c.full_motion_speed_mps)
        a = 1.0 - math.exp(-dt / 0.3)
        self.activity += (motion - self.activity) * a
        target = c.grass_multiplier if on_grass else 1.0
        self.terrain += (target - self.terrain) * (1.0 - math.exp(-dt / c.terrain_tau_s))
        self.phase += 2 * math.pi * self.freq * dt * (0.3 + 0.7 * self.activity)
        e = math.exp(-dt / c.jitter_tau_s)
        self._jitter = self._jitter * e + math.sqrt(1 - e * e) * self.rng.standard_normal(3)

    def _amplitudes(self) -> np.ndarray:
        c = self.cfg
        scale = 1.0 - c.amplitude_jitter * np.clip(np.abs(self._jitter), 0.0, 1.0)
        return self.amp * scale * self.activity * self.terrain

    def rates(self) -> tuple[float, float]:
        """(pitch rate, roll rate) in rad/s now: the derivatives of ``offsets`` at the current amplitude."""
        amp, ph = self._amplitudes(), self.phase_offset
        omega = 2 * math.pi * self.freq * (0.3 + 0.7 * self.activity)
        pitch_rate = amp[1] * math.cos(self.phase + ph[1]) * omega
        roll_rate = amp[2] * math.cos(0.5 * self.phase + ph[2]) * 0.5 * omega
        return float(pitch_rate), float(roll_rate)

    def offsets(self) -> tuple[float, float, float]:
        """(bob metres, pitch radians nose-down positive, roll radians) now."""
        amp = self._amplitudes()
        ph = self.phase_offset
        bob = amp[0] * math.sin(self.phase + ph[0])
        pitch = amp[1] * math.sin(self.phase + ph[1])
        roll = amp[2] * math.sin(0.5 * self.phase + ph[2])
        return float(bob), float(pitch), float(roll)


# ------------------------------------------------------------------------------------------ teleoperator
@dataclass(frozen=True)
class TeleopConfig:
    """A human walking the lane with a joystick: pure pursuit with lag, overshoot and noise.

    He knows only the obstacles he has seen: inside the camera's field of view (``sight_fov_deg``, set to
    the camera's by ``simulate``) and ``sight_range_m``, remembered for ``sight_memory_s``.
    """

    cruise_speed_mps: tuple[float, float] = (1.05, 1.35)  # per route; with slow-downs ~0.25 m per 4 Hz frame
    grass_speed_factor: float = 0.85
    lookahead_min_m: float = 1.3
    lookahead_per_mps: float = 0.8
    lookahead_max_m: float = 2.0
    yaw_gain: float = 1.3  # rad/s per rad of heading error to the lookahead point
    behind_deg: float = 150.0  # beyond this heading error the operator keeps turning the way he was
    turn_slow_deg: float = 75.0  # heading error at which forward speed reaches its floor
    turn_speed_floor: float = 0.12
    anticipate_m: float = 3.0  # slow down when the route turns within this distance
    anticipate_factor: float = 0.7
    lateral_gain: float = 0.8  # strafe per metre of cross-track error
    lateral_max: float = 0.35
    sight_range_m: float = 10.0
    sight_fov_deg: float | None = None  # None: the camera's horizontal field of view
    sight_memory_s: float = 8.0
    avoid_offsets_m: tuple[float, ...] = (0.0, 0.45, -0.45, 0.9, -0.9, 1.35, -1.35, 1.8, -1.8)
    avoid_behind_m: float = 0.6
    avoid_horizon_m: float = 4.0
    avoid_step_m: float = 0.4
    avoid_reach_m: float = 0.8  # a line blocked closer ahead than this cannot be stepped across
    robot_radius_m: float = 0.38
    avoid_margin_m: float = 0.3
    slow_distance_m: float = 4.0
    stop_distance_m: float = 1.2
    sidestep_speed_factor: float = 0.8
    offset_rate_mps: float = 0.8  # how fast the operator shifts the line he walks
    reaction_delay_s: float = 0.25
    smoothing_s: float = 0.2
    noise_std: tuple[float, float, float] = (0.03, 0.03, 0.05)  # lx, ly, rx
    noise_tau_s: float = 0.6
    ry_noise_std: float = 0.004
    deadband: float = 0.02
    goal_slow_m: float = 2.0


class Teleoperator:
    """Produces the joystick for the robot on ``route`` in ``world``; call ``step`` every control tick."""

    def __init__(
        self,
        world: World,
        route: RoutePath,
        cfg: TeleopConfig | None = None,
        kin: KinematicsConfig | None = None,
        rng: np.random.Generator | None = None,
        dt: float = 0.05,
    ) -> None:
        self.world, self.route = world, route
        self.cfg = cfg = cfg or TeleopConfig()
        self.kin = kin or KinematicsConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.dt = dt
        self.cruise = float(self.rng.uniform(*cfg.cruise_speed_mps))
        self.s = 0.0
        self.offset = 0.0
        self._delay = deque([np.zeros(4)] * max(1, int(round(cfg.reaction_delay_s / dt))))
        self._smooth = np.zeros(4)
        self._noise = np.zeros(3)
        self._offsets = np.asarray(cfg.avoid_offsets_m, dtype=float)
        n = int(round((cfg.avoid_horizon_m + cfg.avoid_behind_m) / cfg.avoid_step_m)) + 1
        self._ahead = np.linspace(-cfg.avoid_behind_m, cfg.avoid_horizon_m, n)
        self.last_raw = np.zeros(4)
        self.last_free_m = math.inf
        self._turn_sign = 0.0
        self._now = 0.0
        self._last_seen = np.zeros(0)
        self.fov_deg = float(
            cfg.sight_fov_deg if cfg.sight_fov_deg is not None else world.camera.cfg.hfov_deg
        )

    def known_obstacles(self, state: RobotState, time, max_height: float = 0.45) -> Primitives:
        """The obstacles (reaching below ``max_height``) the operator has seen in the last ``sight_memory_s``."""
        c = self.cfg
        p = self.world.primitives_at(time)
        if len(self._last_seen) != len(p):  # the first call (the scene's primitives never change in number)
            self._last_seen = np.full(len(p), -np.inf)
        rel = p.center[:, :2] - np.array([state.x, state.y])
        dist = np.hypot(rel[:, 0], rel[:, 1])
        radius = np.where(p.kind == BOX, np.hypot(p.size[:, 0], p.size[:, 1]), p.size[:, 0])
        bearing = np.abs(wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - state.yaw))
        half = math.radians(self.fov_deg) / 2 + np.arctan2(radius, np.maximum(dist, 1e-6))
        self._last_seen[(dist - radius <= c.sight_range_m) & (bearing <= half)] = self._now
        return p.select((self._now - self._last_seen <= c.sight_memory_s) & (p.zmin < max_height))

    def _free_distance(self, s: float, known: Primitives) -> np.ndarray:
        """Per candidate offset line, the distance ahead to its first blocked sample (inf: free)."""
        c = self.cfg
        ss = s + self._ahead
        base = self.route.point_at(ss)
        nrm = self.route.normal_at(ss)
        lines = base[None] + self._offsets[:, None, None] * nrm[None]
        if len(known) == 0:
            return np.full(len(self._offsets), np.inf)
        clear = known.footprint_distance(lines.reshape(-1, 2)).min(axis=1).reshape(len(self._offsets), -1)
        blocked = clear < c.robot_radius_m + c.avoid_margin_m
        first = np.argmax(blocked, axis=1)
        return np.where(blocked.any(1), self._ahead[first], np.inf)

    def _choose_offset(self, free: np.ndarray) -> float:
        o = self._offsets
        # a line is reachable when every line between it and the one walked now is clear beside the robot
        # (a human does not strafe through the obstacle he is passing to reach the other side)
        clear_beside = free > self.cfg.avoid_reach_m
        lo, hi = min(self.offset, 0.0), max(self.offset, 0.0)
        reachable = np.array(
            [clear_beside[(o >= min(lo, v) - 1e-9) & (o <= max(hi, v) + 1e-9)].all() for v in o]
        )
        ok = np.isinf(free) & reachable
        if ok[0]:
            return 0.0
        if ok.any():
            # nearest free line, preferring the side already chosen (no dithering)
            penalty = np.abs(o) + 0.5 * ((np.sign(o) != np.sign(self.offset)) & (self.offset != 0))
            return float(o[ok][np.argmin(penalty[ok])])
        if reachable.any():
            return float(o[reachable][np.argmax(free[reachable])])
        return float(o[np.argmin(np.abs(o - self.offset))])  # boxed in: hold the line (and stop)

    def raw_command(self, state: RobotState, time) -> np.ndarray:
        """The operator's intended joystick before delay, smoothing and noise."""
        c, k, route = self.cfg, self.kin, self.route
        xy = np.array([state.x, state.y])
        # progress never runs backwards: after an overshoot the target stays ahead on the route
        self.s = s = max(self.s, route.project(xy, self.s - 1.0, self.s + 3.0))
        free = self._free_distance(s, self.known_obstacles(state, time))
        self._now += self.dt
        target_offset = self._choose_offset(free)
        step = c.offset_rate_mps * self.dt
        self.offset += float(np.clip(target_offset - self.offset, -step, step))
        cur = int(np.argmin(np.abs(self._offsets - self.offset)))
        free_here = float(free[cur])
        self.last_free_m = free_here

        speed = math.hypot(state.v_forward, state.v_left)
        look = float(
            np.clip(c.lookahead_min_m + c.lookahead_per_mps * speed, c.lookahead_min_m, c.lookahead_max_m)
        )
        st = min(s + look, route.length)
        target = route.point_at(st) + self.offset * route.normal_at(st)
        alpha = float(wrap_angle(math.atan2(target[1] - xy[1], target[0] - xy[0]) - state.yaw))
        if abs(alpha) > math.radians(c.behind_deg) and self._turn_sign != 0:
            alpha = math.copysign(abs(alpha), self._turn_sign)  # target nearly behind: keep turning one way
        self._turn_sign = math.copysign(1.0, alpha) if abs(alpha) > math.radians(10.0) else 0.0

        v = self.cruise
        if self.world.on_rough(xy[0], xy[1]):
            v *= c.grass_speed_factor
        v *= float(np.clip(1.0 - abs(alpha) / math.radians(c.turn_slow_deg), c.turn_speed_floor, 1.0))
        dh = abs(
            float(wrap_angle(route.heading_at(min(s + c.anticipate_m, route.length)) - route.heading_at(s)))
        )
        v *= 1.0 - (1.0 - c.anticipate_factor) * min(1.0, dh / (math.pi / 2))
        if free_here <= 0:
            v = 0.0
        elif np.isfinite(free_here):
            v *= float(
                np.clip((free_here - c.stop_distance_m) / (c.slow_distance_m - c.stop_distance_m), 0.0, 1.0)
            )
        if abs(self.offset) > 0.2:
            v *= c.sidestep_speed_factor
        v *= float(np.clip((route.length - s) / c.goal_slow_m, 0.0, 1.0))

        w = float(np.clip(c.yaw_gain * alpha, -k.yaw_rate_max_rps, k.yaw_rate_max_rps))
        line = route.point_at(s) + self.offset * route.normal_at(s)
        e = line - xy
        e_left = -math.sin(state.yaw) * e[0] + math.cos(state.yaw) * e[1]
        lx = -float(np.clip(c.lateral_gain * e_left, -c.lateral_max, c.lateral_max))
        raw = np.array([lx, v / k.v_forward_max_mps, -w / k.yaw_rate_max_rps, 0.0])
        self.last_raw = raw
        return raw

    def step(self, state: RobotState, time) -> np.ndarray:
        """The joystick [lx, ly, rx, ry] the operator holds now (clipped to [-1, 1]).

        ``time`` places the walkers the operator sees (seconds, or per-walker clocks of a ``Crowd``).
        """
        c = self.cfg
        self._delay.append(self.raw_command(state, time))
        delayed = self._delay.popleft()
        a = 1.0 - math.exp(-self.dt / c.smoothing_s) if c.smoothing_s > 0 else 1.0
        self._smooth = self._smooth + (delayed - self._smooth) * a
        e = math.exp(-self.dt / c.noise_tau_s)
        self._noise = self._noise * e + math.sqrt(1 - e * e) * np.asarray(
            c.noise_std
        ) * self.rng.standard_normal(3)
        out = self._smooth.copy()
        out[:3] += self._noise
        out[3] = c.ry_noise_std * self.rng.standard_normal()
        out[np.abs(out) < c.deadband] = 0.0
        return np.clip(out, -1.0, 1.0)


def start_state(route: RoutePath) -> RobotState:
    """The robot at rest at the start of ``route``, facing along its first segment."""
    return replace(
        RobotState(),
        x=float(route.points[0, 0]),
        y=float(route.points[0, 1]),
        yaw=float(route.heading_at(0.0)),
    )
