"""Simulate routes through procedural campuses and write them in the authors' Go2 layout.

Each route draws everything from its own sub-seed ``SeedSequence([seed, split, index])``, so the files
are byte-identical for a seed whatever the number of workers.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from seqdeepipc.data import layout
from seqdeepipc.synthetic import robot
from seqdeepipc.synthetic.camera import Camera, CameraConfig, mounted_camera_pose
from seqdeepipc.synthetic.campus import CampusConfig, build_campus
from seqdeepipc.synthetic.options import read_value, require
from seqdeepipc.synthetic.realism import ExposureWander, RealismConfig, SensorRealism, effect_streams
from seqdeepipc.synthetic.routes import RouteConfig, RoutePath, make_route, map_errors, map_route_points
from seqdeepipc.synthetic.scene import PERSON
from seqdeepipc.synthetic.sensors import GnssConfig, GnssModel, LocalTangentPlane, VioConfig, VioModel
from seqdeepipc.synthetic.world import Crowd, CrowdConfig, LightingConfig, RenderConfig, World

GENERATOR = "seqdeepipc.synthetic"  # dataset.yml's generator: the module that wrote it
# every name dataset.yml may give this generator: a dataset written while it lived in data/ names that module
GENERATOR_NAMES = (GENERATOR, "seqdeepipc.data.synthetic")
GENERATOR_VERSION = 3  # 2: the sensor-realism options (realism.py); 3: the world where the camera decides
# (map route points, walkway lanes, obstacles in the walkway, an operator who sees, timed occlusions)
FRAMES_PER_ROUTE = 200  # 50 s at 4 Hz, about 45 m: junctions and route points tens of metres apart
NOTE = (
    "Synthetic campus for development, tests and method comparison only; "
    "not for training weights to put on a real robot."
)


@dataclass(frozen=True)
class SyntheticConfig:
    """Every parameter of the synthetic world, grouped by part."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    route: RouteConfig = field(default_factory=RouteConfig)
    campus: CampusConfig = field(default_factory=CampusConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    gait: robot.GaitConfig = field(default_factory=robot.GaitConfig)
    kinematics: robot.KinematicsConfig = field(default_factory=robot.KinematicsConfig)
    teleop: robot.TeleopConfig = field(default_factory=robot.TeleopConfig)
    vio: VioConfig = field(default_factory=VioConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    crowd: CrowdConfig = field(default_factory=CrowdConfig)
    realism: RealismConfig = field(default_factory=RealismConfig)
    frame_rate_hz: float = 4.0  # 0.8 m/s -> 0.2 m per frame; wp_gap 5 frames -> waypoints 1 m apart
    control_rate_hz: float = 20.0  # operator and kinematics tick (an integer multiple of the frame rate)
    origin_lat_deg: float = 34.70
    origin_lon_deg: float = 137.41
    origin_spread_m: float = 400.0  # each route's campus lies within this of the origin
    conditions: tuple[str, ...] = ("sunny", "cloudy")  # alternated over the routes of a split
    route_length_margin: float = 1.4  # planned route length over the expected walk
    exposure_jitter: float = 0.03  # auto-exposure wander of the RGB
    exposure_tau_s: float = 3.0

    def check(self) -> None:
        """Refuse options that make no sense, naming the option."""
        self.substeps()
        self.route.check()
        self.campus.check()
        self.realism.check(self.frame_rate_hz)
        t = self.teleop
        require(t.sight_range_m > 0, "teleop.sight_range_m", "> 0 m", t.sight_range_m)
        fov = t.sight_fov_deg
        require(fov is None or 0 < fov <= 360, "teleop.sight_fov_deg", "None or in (0, 360] degrees", fov)
        require(t.sight_memory_s >= 0, "teleop.sight_memory_s", ">= 0 s", t.sight_memory_s)

    def with_options(self, items: list[str] | tuple[str, ...]) -> SyntheticConfig:
        """This config with ``PART.FIELD=VALUE`` items applied (PART: route, campus, teleop, crowd, gait, ...)."""
        cfg = self
        parts = [f.name for f in dataclasses.fields(self) if dataclasses.is_dataclass(getattr(self, f.name))]
        parts.remove("realism")  # its own parser (--realism)
        for item in items:
            key, sep, text = item.partition("=")
            part, _, name = key.strip().partition(".")
            if not sep or part not in parts:
                raise ValueError(f"world option {item!r}: expected PART.FIELD=VALUE with PART one of {parts}")
            current = getattr(cfg, part)
            fields = [f.name for f in dataclasses.fields(current)]
            if name not in fields:
                raise ValueError(f"world option {part}.{name}: unknown field; {part} has {fields}")
            value = read_value(f"{part}.{name}", text, getattr(current, name), "world option")
            cfg = dataclasses.replace(cfg, **{part: dataclasses.replace(current, **{name: value})})
        return cfg

    def substeps(self) -> int:
        ratio = self.control_rate_hz / self.frame_rate_hz
        if self.frame_rate_hz <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"control_rate_hz ({self.control_rate_hz}) must be a positive integer multiple of "
                f"frame_rate_hz ({self.frame_rate_hz})"
            )
        return int(round(ratio))

    def gnss_model(
        self,
        rng: np.random.Generator,
        plane: LocalTangentPlane,
        world: World,
        realism_seed: np.random.SeedSequence,
    ) -> GnssModel:
        """The robot's GNSS receiver in ``world``: this config's receiver, multipath off its tall buildings,
        and the realism's float episodes and outages (the outages drawn from ``realism_seed``'s stream)."""
        return GnssModel(
            self.gnss,
            rng,
            plane,
            world.tall_buildings(self.gnss.multipath_min_height_m),
            self.realism.gnss_float,
            self.realism.gnss_outage,
            effect_streams(realism_seed)["gnss_outage"],
        )


@dataclass
class RouteScene:
    """One route's world, planned route and random streams."""

    name: str
    split: str
    index: int
    condition: str
    world: World
    route: RoutePath
    plane: LocalTangentPlane
    rngs: dict
    realism_seed: np.random.SeedSequence  # the realism effects' streams (realism.effect_streams)
    route_point_s: np.ndarray  # arclengths along the lane of the junctions the map's route points mark
    route_point_xy: np.ndarray  # the map's route points (world metres, with their map error), R x 2
    goal_error: np.ndarray  # the map error of the goal (metres, 2)
    goal_clearance_m: float


@dataclass
class Frame:
    """The simulated truth and the logged sensors at one frame time."""

    time: float
    state: robot.RobotState
    gait: tuple[float, float, float]  # bob m, pitch rad, roll rad
    joystick: np.ndarray
    local_xyz: list[float]
    local_xyzw: list[float]
    latlon: tuple[float, float]
    progress_m: float
    gnss_mode: str  # fix, float or outage
    pitch_rate: float  # the gait's, rad/s (motion blur)
    walker_clock: np.ndarray  # pass as ``time`` to World.render to place the people as simulated
    person_m: float = math.inf  # distance to the nearest person
    junction_m: float = math.inf  # distance along the lane to the nearest junction


def _streams(seed: int, split: str, index: int) -> tuple[dict, np.random.SeedSequence]:
    names = ("route", "lighting", "campus", "gait", "teleop", "vio", "gnss", "render", "map")
    ss = np.random.SeedSequence([int(seed), layout.SPLITS.index(split), int(index)])
    children = ss.spawn(len(names) + 1)  # the last one seeds the realism effects
    return {n: np.random.default_rng(c) for n, c in zip(names, children)}, children[-1]


def make_route_scene(
    seed: int, split: str, index: int, frames: int, config: SyntheticConfig | None = None
) -> RouteScene:
    """Rebuild the world and planned route of route ``index`` of ``split`` (as ``generate`` does)."""
    cfg = config or SyntheticConfig()
    rngs, realism_seed = _streams(seed, split, index)
    condition = cfg.conditions[index % len(cfg.conditions)]
    travel = frames / cfg.frame_rate_hz * cfg.teleop.cruise_speed_mps[1]
    route = make_route(rngs["route"], travel * cfg.route_length_margin + 10.0, cfg.route)
    east, north = rngs["route"].uniform(-cfg.origin_spread_m, cfg.origin_spread_m, 2)
    lat0, lon0 = LocalTangentPlane(cfg.origin_lat_deg, cfg.origin_lon_deg).to_latlon(east, north)
    lighting = cfg.lighting.make(condition, rngs["lighting"])
    rp_s, rp_xy = map_route_points(route, rngs["map"], cfg.route)
    goal_error = map_errors(rngs["map"], 1, cfg.route.map_error_m)[0]
    world = build_campus(
        route,
        rngs["campus"],
        lighting,
        cfg.campus,
        travel_m=travel,
        keepout_s=rp_s,
        camera=Camera(cfg.camera),
        render_cfg=cfg.render,
    )
    return RouteScene(
        f"r{index:02d}_{condition}",
        split,
        index,
        condition,
        world,
        route,
        LocalTangentPlane(float(lat0), float(lon0)),
        rngs,
        realism_seed,
        rp_s,
        rp_xy,
        goal_error,
        cfg.route.goal_clearance_m,
    )


def simulate(scene: RouteScene, frames: int, config: SyntheticConfig | None = None) -> list[Frame]:
    """Drive the robot along the scene's route with the teleoperator; one ``Frame`` per dataset frame."""
    cfg = config or SyntheticConfig()
    sub = cfg.substeps()
    dt = 1.0 / cfg.control_rate_hz
    world, route, rngs = scene.world, scene.route, scene.rngs
    kin = robot.Go2Kinematics(cfg.kinematics)
    teleop = robot.Teleoperator(world, route, cfg.teleop, cfg.kinematics, rngs["teleop"], dt)
    people = world.static.center[world.static.cls == PERSON, :2]
    gait = robot.Gait(cfg.gait, rngs["gait"])
    state = robot.start_state(route)
    vio = VioModel(cfg.vio, rngs["vio"], state.x, state.y, state.yaw)
    gnss = cfg.gnss_model(rngs["gnss"], scene.plane, world, scene.realism_seed)
    crowd = Crowd(world.walkers, cfg.crowd)
    out = []
    for k in range(frames):
        t0 = k * sub * dt
        for j in range(sub):
            joy = teleop.step(state, crowd.clock)
            if j == 0:
                bob, pitch, roll = gait.offsets()
                xyz, quat = vio.pose(bob, pitch, roll)
                latlon = gnss.measure(t0, state.x, state.y)
                gait_now, clock = (bob, pitch, roll), crowd.clock.copy()
                pitch_rate = gait.rates()[0]
                here = np.array([state.x, state.y])
                walkers = [w.position(t) for w, t in zip(world.walkers, clock)]
                crowd_xy = np.vstack([people, *walkers]) if len(people) or walkers else np.zeros((0, 2))
                person_m = float(np.hypot(*(crowd_xy - here).T).min()) if len(crowd_xy) else math.inf
                junction_m = float(np.abs(route.turn_s - teleop.s).min()) if len(route.turn_s) else math.inf
                out.append(
                    Frame(
                        t0,
                        state,
                        gait_now,
                        joy,
                        xyz,
                        quat,
                        latlon,
                        teleop.s,
                        gnss.last_mode,
                        pitch_rate,
                        clock,
                        person_m,
                        junction_m,
                    )
                )
            state = kin.step(state, joy, dt)
            crowd.step(dt, (state.x, state.y))
            on_grass = bool(world.on_rough(state.x, state.y))
            gait.step(dt, math.hypot(state.v_forward, state.v_left), state.yaw_rate, on_grass)
            vio.update(state.x, state.y, state.yaw)
    return out


def _meta(f: Frame) -> dict:
    return {
        "local_position_xyz": [round(float(v), 5) for v in f.local_xyz],
        "local_orientation_xyzw": [round(float(v), 7) for v in f.local_xyzw],
        "global_position_latlon": [round(float(v), 9) for v in f.latlon],
        "ctrl_lxy_rxy": [round(float(v), 4) for v in f.joystick],
    }


def route_points(scene: RouteScene, frames: list[Frame]) -> tuple[list[float], list[float], RoutePath]:
    """The walked part of the route: (lats, lons) of the map's route points passed and of the goal (each with
    its map error), and the walked lane itself."""
    s_end = max(f.progress_m for f in frames)
    walked = scene.route.truncated(s_end)
    keep = scene.route_point_s < s_end - scene.goal_clearance_m
    pts = np.vstack([scene.route_point_xy[keep].reshape(-1, 2), walked.points[-1:] + scene.goal_error])
    if len(pts) < 2:  # a walk too short to reach any route point: start and goal
        pts = np.vstack([walked.points[:1], pts])
    lat, lon = scene.plane.to_latlon(pts[:, 0], pts[:, 1])
    return [float(v) for v in np.atleast_1d(lat)], [float(v) for v in np.atleast_1d(lon)], walked


def write_route(
    out: Path,
    split: str,
    index: int,
    frames: int,
    seed: int,
    config: SyntheticConfig | None = None,
    progress=None,
) -> dict:
    """Simulate, render and write one route; returns a small summary for dataset.yml."""
    cfg = config or SyntheticConfig()
    scene = make_route_scene(seed, split, index, frames, cfg)
    traj = simulate(scene, frames, cfg)
    route_dir = layout.split_dir(out, split) / scene.name
    stems = [f"{k:06d}" for k in range(frames)]
    for d in ("meta", "camera/rgb", "camera/depth/cld_interp", "camera/seg/map"):
        (route_dir / d).mkdir(parents=True, exist_ok=True)
    rng = scene.rngs["render"]
    camera = scene.world.camera
    wander = ExposureWander(cfg.exposure_jitter, cfg.exposure_tau_s, cfg.frame_rate_hz, rng)
    realism = SensorRealism(cfg.realism, cfg.frame_rate_hz, scene.realism_seed)
    occluded = holes = near_frames = 0.0
    for stem, f in zip(stems, traj):
        exposure = wander.step()
        pose = mounted_camera_pose(cfg.camera, f.state.x, f.state.y, f.state.yaw, *f.gait)
        near = (
            f.person_m <= cfg.realism.close_occlusion.near_person_m
            or f.junction_m <= cfg.realism.close_occlusion.near_junction_m
        )
        rgb, xyz, seg = realism.capture(
            scene.world, camera, pose, f.walker_clock, rng, exposure, f.state.yaw_rate, f.pitch_rate, near
        )
        near_frames += near
        occluded += realism.last["occluded_share"] > 0
        holes += realism.last["hole_share"]
        files = layout.frame_files(route_dir, stem)
        if not cv2.imwrite(str(files["rgb"]), np.ascontiguousarray(rgb[..., ::-1])):
            raise OSError(f"{files['rgb']}: cv2.imwrite failed")
        if not cv2.imwrite(str(files["seg"]), seg):
            raise OSError(f"{files['seg']}: cv2.imwrite failed")
        np.save(files["cloud"], xyz)
        layout.write_yaml(files["meta"], _meta(f))
        if progress is not None:
            progress(1)
    lats, lons, walked = route_points(scene, traj)
    layout.write_routepoints(route_dir, lats, lons)
    return {
        "name": scene.name,
        "split": split,
        "index": index,
        "condition": scene.condition,
        "frames": frames,
        "distance_m": round(float(walked.length), 2),
        "route_points": len(lats),
        "gnss_float_fraction": round(sum(f.gnss_mode == "float" for f in traj) / max(1, len(traj)), 3),
        "gnss_outage_fraction": round(sum(f.gnss_mode == "outage" for f in traj) / max(1, len(traj)), 3),
        "occluded_frames": int(occluded),
        "near_people_or_junction_frames": int(near_frames),
        "walkway_obstacles": scene.world.walkway_obstacles,
        "depth_hole_share": round(holes / max(1, len(traj)), 4),
    }


def _init_worker() -> None:
    cv2.setNumThreads(1)  # one process per core already


def _plain(v):
    """Dataclass / tuple trees as YAML-safe lists and dicts."""
    if dataclasses.is_dataclass(v):
        return {k: _plain(x) for k, x in dataclasses.asdict(v).items()}
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def _clear_previous(out: Path, overwrite: bool) -> None:
    old = [layout.split_dir(out, s) for s in layout.SPLITS if layout.split_dir(out, s).exists()]
    meta = out / layout.METADATA_FILE
    if meta.exists():
        old.append(meta)
    if old and not overwrite:
        raise FileExistsError(
            f"{out}: already holds a dataset ({', '.join(p.name for p in old)}); "
            "pass overwrite=True (--overwrite) to replace it"
        )
    for p in old:
        shutil.rmtree(p) if p.is_dir() else p.unlink()


def generate(
    out: str | os.PathLike,
    routes: tuple[int, int, int] = (16, 5, 5),
    frames: int = FRAMES_PER_ROUTE,
    size: tuple[int, int] = (256, 144),
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    config: SyntheticConfig | None = None,
    overwrite: bool = False,
) -> dict:
    """Write a synthetic dataset root at ``out``; returns stats (frames, seconds, frames_per_s, bytes).

    ``routes`` = (train, val, test) route counts, ``frames`` per route, ``size`` = (width, height).
    """
    if len(routes) != 3 or any(int(n) < 0 for n in routes):
        raise ValueError(f"routes must be three non-negative counts (train, val, test), got {routes}")
    if int(frames) < 1:
        raise ValueError(f"frames must be at least 1, got {frames}")
    if len(size) != 2:
        raise ValueError(f"size must be (width, height), got {size}")
    cfg = config or SyntheticConfig()
    cfg = dataclasses.replace(
        cfg, camera=dataclasses.replace(cfg.camera, width=int(size[0]), height=int(size[1]))
    )
    cfg.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _clear_previous(out, overwrite)
    jobs = [(split, i) for split, n in zip(layout.SPLITS, routes) for i in range(int(n))]
    total = len(jobs) * int(frames)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="frame", desc="synthetic", dynamic_ncols=True)
    t0 = time.perf_counter()
    summaries = []
    try:
        if workers <= 1 or len(jobs) <= 1:
            for split, i in jobs:
                summaries.append(
                    write_route(out, split, i, int(frames), seed, cfg, bar.update if bar else None)
                )
        else:
            ctx = multiprocessing.get_context("spawn")  # no fork of a process with threads (tqdm, torch)
            n = min(int(workers), len(jobs))
            with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker) as pool:
                futs = {
                    pool.submit(write_route, out, split, i, int(frames), seed, cfg): (split, i)
                    for split, i in jobs
                }
                for fut in as_completed(futs):
                    summaries.append(fut.result())
                    if bar:
                        bar.update(int(frames))
    finally:
        if bar:
            bar.close()
    seconds = time.perf_counter() - t0
    order = {job: k for k, job in enumerate(jobs)}
    summaries.sort(key=lambda s: order[(s["split"], s["index"])])
    cam = Camera(cfg.camera)
    layout.write_metadata(
        out,
        generator=GENERATOR,
        generator_version=GENERATOR_VERSION,
        seed=int(seed),
        frames_per_route=int(frames),
        frame_rate_hz=float(cfg.frame_rate_hz),
        camera={
            **cam.intrinsics(),
            "hfov_deg": cfg.camera.hfov_deg,
            "mount_height_m": cfg.camera.mount_height_m,
            "mount_pitch_deg": cfg.camera.mount_pitch_deg,
            "depth_range_m": [cfg.camera.depth_min_m, cfg.camera.depth_max_m],
            "frame": "x forward, y left, z up (ZED RIGHT_HANDED_Z_UP_X_FWD)",
        },
        origin_latlon=[cfg.origin_lat_deg, cfg.origin_lon_deg],
        routes={s: [m["name"] for m in summaries if m["split"] == s] for s in layout.SPLITS},
        conditions={f"{m['split']}/{m['name']}": m["condition"] for m in summaries},
        route_summaries=[{k: v for k, v in m.items()} for m in summaries],
        note=NOTE,
        realism=cfg.realism.enabled(),
        config=_plain(cfg),
    )
    nbytes = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return {
        "routes": len(jobs),
        "frames": total,
        "seconds": round(seconds, 3),
        "frames_per_s": round(total / seconds, 2) if seconds > 0 else float("inf"),
        "bytes": int(nbytes),
        "out": str(out),
    }
