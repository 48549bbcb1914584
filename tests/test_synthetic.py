"""The synthetic Go2 world: layout, determinism, rendering geometry, robot, sensors, teleoperator."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from seqdeepipc import cli
from seqdeepipc.data import layout
from seqdeepipc.synthetic import (
    Camera,
    CameraConfig,
    CameraPose,
    Footprint,
    Gait,
    GaitConfig,
    Go2Kinematics,
    GroundStrip,
    KinematicsConfig,
    RobotState,
    RoutePath,
    SyntheticConfig,
    Teleoperator,
    World,
    generate,
    make_route_scene,
    simulate,
)
from seqdeepipc.synthetic.robot import start_state
from seqdeepipc.synthetic.scene import BUILDING, CAR, SIDEWALK, SKY, TERRAIN, PrimitiveBuilder
from seqdeepipc.synthetic.sensors import (
    GnssConfig,
    GnssModel,
    LocalTangentPlane,
    TallBuilding,
    quaternion_xyzw_to_yaw,
)
from seqdeepipc.synthetic.world import Crowd, CrowdConfig, LightingConfig, Walker, add_person
from seqdeepipc.synthetic.writer import route_points

TINY = dict(routes=(1, 1, 1), frames=6, size=(64, 36), seed=0, progress=False)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("syn") / "a"
    generate(root, **TINY)
    return root


# ------------------------------------------------------------------------------------------ writer
def test_same_seed_gives_identical_bytes_whatever_the_workers(tiny, tmp_path):
    generate(tmp_path / "b", **{**TINY, "seed": 0}, workers=2)
    a, b = _files(tiny), _files(tmp_path / "b")
    assert a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []


def test_different_seed_gives_different_data(tiny, tmp_path):
    generate(tmp_path / "c", **{**TINY, "seed": 1})
    a, c = _files(tiny), _files(tmp_path / "c")
    rgb = [k for k in a if k.endswith(".png") and "/rgb/" in k]
    assert rgb and all(k in c and a[k] != c[k] for k in rgb)


def test_layout_is_exactly_the_go2_layout(tiny):
    meta = layout.read_metadata(tiny)
    assert meta["generator"] == "seqdeepipc.synthetic"
    assert meta["frame_rate_hz"] == 4.0 and meta["seed"] == 0
    cam = Camera(CameraConfig(width=64, height=36))
    assert {k: meta["camera"][k] for k in ("fx", "fy", "cx", "cy", "width", "height")} == cam.intrinsics()
    assert "not for" in meta["note"]
    for split in layout.SPLITS:
        names = layout.route_names(tiny, split)
        assert names == meta["routes"][split] == ["r00_sunny"]
        rd = layout.split_dir(tiny, split) / names[0]
        assert layout.frame_stems(rd) == [f"{k:06d}" for k in range(6)]
        lats, lons = layout.read_routepoints(rd)
        assert (
            len(lats) >= 2 and all(34.69 < v < 34.71 for v in lats) and all(137.40 < v < 137.42 for v in lons)
        )
        for stem in layout.frame_stems(rd):
            files = layout.frame_files(rd, stem)
            rgb = cv2.imread(str(files["rgb"]), cv2.IMREAD_UNCHANGED)
            assert rgb.shape == (36, 64, 3) and rgb.dtype == np.uint8
            seg = cv2.imread(str(files["seg"]), cv2.IMREAD_UNCHANGED)
            assert seg.shape == (36, 64) and seg.dtype == np.uint8
            assert set(np.unique(seg)) <= set(range(19)) | {255}
            cloud = np.load(files["cloud"])
            assert cloud.shape == (36, 64, 3) and cloud.dtype == np.float32
            m = layout.read_yaml(files["meta"])
            assert {k: len(v) for k, v in m.items()} == layout.META_KEYS
            assert all(-1.0 <= v <= 1.0 for v in m["ctrl_lxy_rxy"])
            assert abs(np.linalg.norm(m["local_orientation_xyzw"]) - 1.0) < 1e-5


def test_rgb_on_disk_is_bgr(tiny):
    """cv2 convention: the sky (blue in RGB) has a larger first channel on disk."""
    rd = layout.split_dir(tiny, "train") / "r00_sunny"
    bgr = cv2.imread(str(layout.rgb_file(rd, "000000")))
    seg = cv2.imread(str(layout.seg_file(rd, "000000")), cv2.IMREAD_UNCHANGED)
    sky = bgr[seg == SKY].astype(float)
    assert len(sky) > 20 and sky[:, 0].mean() > sky[:, 2].mean()


def test_generate_refuses_bad_input_and_existing_data(tiny, tmp_path):
    with pytest.raises(ValueError, match="three non-negative counts"):
        generate(tmp_path / "x", routes=(1, 2), frames=2, progress=False)
    with pytest.raises(ValueError, match="frames must be at least 1"):
        generate(tmp_path / "x", routes=(1, 0, 0), frames=0, progress=False)
    with pytest.raises(FileExistsError, match="overwrite"):
        generate(tiny, **TINY)
    assert cli.run("synthetic", [f"out={tmp_path / 'y'}", "size=64by36"]) == 2


def test_cli_writes_a_dataset(tmp_path, capsys):
    argv = [f"out={tmp_path / 'd'}", "routes=1,0,0", "frames=3", "size=18x32", "workers=1", "progress=false"]
    assert cli.run("synthetic", argv) == 0
    assert '"frames": 3' in capsys.readouterr().out
    assert layout.frame_stems(layout.split_dir(tmp_path / "d", "train") / "r00_sunny") == [
        "000000",
        "000001",
        "000002",
    ]


# ------------------------------------------------------------------------------------------ rendering
def _box_world(distance: float, cam: Camera, strips=()) -> World:
    pb = PrimitiveBuilder()
    # a 1 m deep, 2 m wide, 2 m tall car-labelled box whose near face is `distance` ahead (east)
    pb.box(distance + 0.5, 0.0, 0.0, 2.0, 1.0, 2.0, 0.0, CAR, (0.8, 0.1, 0.1))
    return World(pb.build(), strips, LightingConfig().make("cloudy", np.random.default_rng(0)), camera=cam)


def test_box_straight_ahead_gives_its_range_at_the_centre_pixel():
    cam = Camera(CameraConfig(width=65, height=37))
    world = _box_world(5.0, cam)
    pose = CameraPose.from_euler(0.0, 0.0, 0.45)
    rgb, xyz, seg = world.render(pose)
    cv, cu = 18, 32  # the optical axis
    assert seg[cv, cu] == CAR
    np.testing.assert_allclose(xyz[cv, cu], [5.0, 0.0, 0.0], atol=1e-4)
    sigma = cam.cfg.depth_noise_k_per_m * 25.0
    ranges = [np.linalg.norm(world.render(pose, rng=np.random.default_rng(s))[1][cv, cu]) for s in range(40)]
    assert abs(np.mean(ranges) - 5.0) < 3 * sigma / math.sqrt(40)
    assert 0.5 * sigma < np.std(ranges) < 1.5 * sigma


def test_labels_depth_and_sky_are_pixel_aligned_with_an_independent_ray_cast():
    cam = Camera(CameraConfig(width=48, height=27, occlusion_jump_rel=0.0))  # no stereo holes here
    strip = GroundStrip((-5.0, 0.0), (30.0, 0.0), 1.0, SIDEWALK, (0.6, 0.6, 0.6))
    world = _box_world(6.0, cam, strips=[strip])
    h = 0.45
    rgb, xyz, seg = world.render(CameraPose.from_euler(0.0, 0.0, h))
    d = cam.dirs.astype(np.float64)  # level pose: world = camera axes (x east = forward, y north = left)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.stack([(6.0 - 0.0) / d[..., 0], (7.0 - 0.0) / d[..., 0]])
        ty = np.stack([(-1.0) / d[..., 1], (1.0) / d[..., 1]])
        tz = np.stack([(0.0 - h) / d[..., 2], (2.0 - h) / d[..., 2]])
    near = np.maximum.reduce([tx.min(0), ty.min(0), tz.min(0)])
    far = np.minimum.reduce([tx.max(0), ty.max(0), tz.max(0)])
    box = (far >= near) & (near > 0)
    with np.errstate(divide="ignore"):
        t_ground = np.where(d[..., 2] < 0, -h / d[..., 2], np.inf)
    box &= near < t_ground
    np.testing.assert_array_equal(seg == CAR, box)
    rng_m = np.linalg.norm(xyz, axis=-1)
    np.testing.assert_allclose(rng_m[box], near[box], rtol=1e-4)
    sky = ~box & (d[..., 2] >= 0)
    assert sky.any() and (seg[sky] == SKY).all() and np.isnan(xyz[sky]).all()
    ground = ~box & ~sky & (t_ground <= cam.cfg.depth_max_m)
    assert ground.any()
    np.testing.assert_allclose(xyz[ground][:, 2], -h, atol=1e-4)  # level pose: ground at -mount height
    gy = t_ground[ground] * d[ground][:, 1]
    np.testing.assert_array_equal(seg[ground], np.where(np.abs(gy) <= 1.0, SIDEWALK, TERRAIN))
    assert (seg[ground] == SIDEWALK).any() and (seg[ground] == TERRAIN).any()
    # colours differ between the red box and the sky
    assert rgb[box][:, 0].mean() > rgb[box][:, 2].mean() + 50


def test_depth_model_noise_grows_with_range_squared_and_marks_invalid():
    cam = Camera(CameraConfig(width=200, height=100))
    rng = np.random.default_rng(0)
    for r, rel in ((3.0, 0.01), (15.0, 0.05)):
        x = np.linalg.norm(cam.measure_cloud(np.full((100, 200), r, np.float32), rng), axis=-1)
        x = x[np.isfinite(x)]
        assert abs(x.std() / r - rel) < 0.15 * rel
    far = cam.measure_cloud(np.full((100, 200), np.inf, np.float32), rng)
    assert np.isnan(far).mean() > 0.9 and np.isposinf(far).any() and not np.isfinite(far).any()
    assert np.isneginf(cam.measure_cloud(np.full((100, 200), 0.2, np.float32), rng)).all()
    # stereo occlusion: the background just left of a nearer object's left edge has no depth
    step = np.full((4, 10), 10.0, np.float32)
    step[:, 6:] = 3.0
    holes = np.isnan(Camera(CameraConfig(width=10, height=4)).measure_cloud(step)[..., 0])
    np.testing.assert_array_equal(holes, np.broadcast_to(np.arange(10) == 5, (4, 10)))


def test_render_samples_scene_from_a_generated_campus():
    scene = make_route_scene(3, "train", 0, 40, SyntheticConfig(camera=CameraConfig(width=64, height=36)))
    rgb, xyz, seg = scene.world.render(
        CameraPose.from_euler(0.0, 0.0, 0.45, float(scene.route.heading_at(0.0)))
    )
    assert rgb.shape == (36, 64, 3) and xyz.dtype == np.float32 and seg.dtype == np.uint8
    classes = set(np.unique(seg))
    assert SKY in classes and classes & {0, 1, TERRAIN}
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 100  # textured, not flat colours


def test_collides_and_walkable():
    pb = PrimitiveBuilder()
    pb.box(5.0, 0.0, 0.0, 10.0, 4.0, 4.0, 0.3, BUILDING, (0.5, 0.5, 0.5))
    add_person(pb, -3.0, 0.0, 1.7, (1, 0, 0), (0, 0, 1))
    world = World(pb.build())
    assert world.collides(Footprint(2.8, 0.0, 0.0))
    assert not world.collides(Footprint(2.4, 0.0, 0.0))  # 0.35 m of body ahead ends before the wall
    assert world.collides(Footprint(-3.3, 0.2, math.pi / 2))
    assert not world.collides(Footprint(-3.0, 1.0, 0.0))
    np.testing.assert_array_equal(
        world.walkable([5.0, 0.0, -3.0, -3.0], [0.0, 0.0, 0.0, 0.5]), [False, True, False, True]
    )


# ------------------------------------------------------------------------------------------ robot
def _run_gait(on_grass: bool, seed=0, seconds=20.0, dt=0.01):
    gait = Gait(GaitConfig(), np.random.default_rng(seed))
    out = []
    for k in range(int(seconds / dt)):
        gait.step(dt, 0.8, 0.0, on_grass)
        if k * dt > 3.0:
            out.append(gait.offsets())
    return gait, np.array(out)


def test_gait_amplitudes_are_within_the_configured_range():
    cfg = GaitConfig()
    for seed in range(4):
        gait, o = _run_gait(False, seed)
        peak = np.abs(o).max(0)
        lo = np.array(
            [
                cfg.bob_amplitude_m[0],
                math.radians(cfg.pitch_amplitude_deg[0]),
                math.radians(cfg.roll_amplitude_deg[0]),
            ]
        )
        hi = np.array(
            [
                cfg.bob_amplitude_m[1],
                math.radians(cfg.pitch_amplitude_deg[1]),
                math.radians(cfg.roll_amplitude_deg[1]),
            ]
        )
        assert (peak <= gait.amp + 1e-12).all() and (gait.amp <= hi).all()
        assert (peak >= lo * (1 - cfg.amplitude_jitter)).all()
        _, og = _run_gait(True, seed)
        ratio = np.abs(og).max(0) / peak
        assert ((ratio > 2.0) & (ratio <= cfg.grass_multiplier * 1.001 / (1 - cfg.amplitude_jitter))).all()
    # sampled at the 4 Hz frame rate the oscillation looks like frame-to-frame jitter
    pitch_4hz = o[::25, 1]
    assert np.degrees(np.abs(np.diff(pitch_4hz))).mean() > 0.5


def test_kinematics_respect_velocity_and_acceleration_limits():
    cfg = KinematicsConfig()
    kin = Go2Kinematics(cfg)
    rng = np.random.default_rng(0)
    s, dt = RobotState(), 0.05
    joys = np.repeat(rng.uniform(-1, 1, (30, 4)), 20, axis=0)  # each stick position held for 1 s
    for joy in joys:
        n = kin.step(s, joy, dt)
        assert -cfg.v_backward_max_mps - 1e-12 <= n.v_forward <= cfg.v_forward_max_mps + 1e-12
        assert (
            abs(n.v_left) <= cfg.v_lateral_max_mps + 1e-12 and abs(n.yaw_rate) <= cfg.yaw_rate_max_rps + 1e-12
        )
        assert abs(n.v_forward - s.v_forward) <= cfg.a_forward_max_mps2 * dt + 1e-12
        assert abs(n.v_left - s.v_left) <= cfg.a_lateral_max_mps2 * dt + 1e-12
        assert abs(n.yaw_rate - s.yaw_rate) <= cfg.yaw_accel_max_rps2 * dt + 1e-12
        s = n
    # full stick: forward speed saturates; negative lx / rx move and turn LEFT (CCW)
    s = RobotState()
    for _ in range(100):
        s = kin.step(s, [-1.0, 1.0, -1.0, 0.0], dt)
    assert s.v_forward == pytest.approx(cfg.v_forward_max_mps)
    assert s.v_left == pytest.approx(cfg.v_lateral_max_mps) and s.yaw_rate == pytest.approx(
        cfg.yaw_rate_max_rps
    )
    # command lag: with acceleration unlimited, one tick after a step the speed is the first-order response
    quick = KinematicsConfig(a_forward_max_mps2=1e6)
    v1 = Go2Kinematics(quick).step(RobotState(), [0, 1, 0, 0], dt).v_forward
    assert v1 == pytest.approx(quick.v_forward_max_mps * (1 - math.exp(-dt / quick.command_lag_s)))


# ------------------------------------------------------------------------------------------ sensors
def test_local_tangent_plane_matches_wgs84_radii_and_round_trips():
    plane = LocalTangentPlane(34.70, 137.41)
    a, e2 = 6378137.0, 0.00669437999014
    s2 = math.sin(math.radians(34.70)) ** 2
    m_per_deg_lat = math.pi / 180 * a * (1 - e2) / (1 - e2 * s2) ** 1.5
    lat, lon = plane.to_latlon(0.0, m_per_deg_lat * 1e-3)
    assert lat == pytest.approx(34.701, abs=1e-12) and lon == pytest.approx(137.41, abs=1e-12)
    e, n = plane.to_east_north(*plane.to_latlon(123.4, -56.7))
    assert e == pytest.approx(123.4, abs=1e-6) and n == pytest.approx(-56.7, abs=1e-6)


def _gnss_errors(x, y, seed=0, n=480, **cfg):
    plane = LocalTangentPlane(34.70, 137.41)
    tower = TallBuilding(0.0, 0.0, 10.0, 10.0, 0.0, 30.0)
    g = GnssModel(GnssConfig(**cfg), np.random.default_rng(seed), plane, [tower])
    out = []
    for k in range(n):
        e, nn = plane.to_east_north(*g.measure(k * 0.25, x, y))
        out.append((e - x, nn - y))
    return np.array(out)


def test_gnss_is_centimetre_in_the_open_and_biased_metres_near_tall_buildings():
    far = np.hypot(*_gnss_errors(100.0, 60.0, float_rate_per_s=0.0).T)
    assert np.sqrt((far**2).mean()) < 0.04
    near_xy = _gnss_errors(12.0, 0.0)  # 2 m from the tower's facade
    near = np.hypot(*near_xy.T)
    assert np.median(near) > 0.8
    # persistent: errors 1 s apart are strongly correlated, and the mean error is a bias of metres
    ex = near_xy[:, 0] - near_xy[:, 0].mean()
    assert np.corrcoef(ex[:-4], ex[4:])[0, 1] > 0.7
    assert np.linalg.norm(near_xy.mean(0)) > 0.5
    # float-mode episodes in the open: decimetres, occasionally
    open_float = np.hypot(*_gnss_errors(100.0, 60.0, seed=3, n=4000, float_rate_per_s=1 / 60).T)
    frac = (open_float > 0.05).mean()
    assert 0.02 < frac < 0.6 and open_float.max() < 2.0


def test_gnss_rate_holds_the_fix_between_updates():
    plane = LocalTangentPlane(34.70, 137.41)
    g = GnssModel(GnssConfig(rate_hz=1.0), np.random.default_rng(0), plane)
    fixes = [g.measure(k * 0.25, 0.2 * k, 0.0) for k in range(12)]  # 4 Hz frames, robot moving east
    assert len(set(fixes)) == 3 and fixes[0] == fixes[3] != fixes[4] == fixes[7]


# ------------------------------------------------------------------------------------------ teleoperator
def _drive(world: World, route: RoutePath, seconds: float, seed: int = 0, dt: float = 0.05):
    kin = Go2Kinematics()
    op = Teleoperator(world, route, rng=np.random.default_rng(seed), dt=dt)
    s = start_state(route)
    log = []
    for k in range(int(seconds / dt)):
        joy = op.step(s, k * dt)
        log.append((s, joy, op.s))
        s = kin.step(s, joy, dt)
    return log


def test_yaw_command_follows_the_turn_ahead():
    for side, sign in (("left", -1.0), ("right", 1.0)):
        route = RoutePath([(0.0, 0.0), (8.0, 0.0), (8.0, 10.0 if side == "left" else -10.0)])
        log = _drive(World(), route, 16.0)
        rx = [j[2] for st, j, s in log if 6.5 < s < 9.5]
        assert rx and np.sign(np.mean(rx)) == sign and abs(np.mean(rx)) > 0.2
        assert all(np.all(np.abs(j) <= 1.0) for _, j, _ in log)
        last = log[-1][0]
        assert abs(last.x - 8.0) < 0.8 and np.sign(last.y) == (1 if side == "left" else -1)


def test_operator_slows_and_steps_around_a_person_in_the_path():
    route = RoutePath([(0.0, 0.0), (30.0, 0.0)])
    pb = PrimitiveBuilder()
    add_person(pb, 9.0, 0.0, 1.7, (1, 0, 0), (0, 0, 1))
    with_person = World(pb.build())
    free = _drive(World(), route, 25.0)
    blocked = _drive(with_person, route, 25.0)

    def ly_near(log):
        return np.mean([j[1] for st, j, s in log if 5.0 < st.x < 8.5])

    assert ly_near(blocked) < ly_near(free) - 0.05
    assert not any(with_person.collides(Footprint(st.x, st.y, st.yaw)) for st, _, _ in blocked)
    beside = [abs(st.y) for st, _, _ in blocked if 8.5 < st.x < 9.5]
    assert beside and min(beside) > 0.5  # it stepped aside
    assert blocked[-1][0].x > 12.0  # and went on


# ------------------------------------------------------------------------------------------ odometry
def test_vio_follows_the_true_path_with_bounded_drift_and_walks_about_0_2_m_per_frame():
    cfg = SyntheticConfig()
    scene = make_route_scene(5, "val", 1, 140, cfg)
    traj = simulate(scene, 140, cfg)
    s0 = traj[0].state
    c, s = math.cos(s0.yaw), math.sin(s0.yaw)
    true = np.array(
        [
            [
                c * (f.state.x - s0.x) + s * (f.state.y - s0.y),
                -s * (f.state.x - s0.x) + c * (f.state.y - s0.y),
            ]
            for f in traj
        ]
    )
    vio = np.array([f.local_xyz[:2] for f in traj])
    step = np.linalg.norm(np.diff(true, axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(step)])
    err = np.linalg.norm(vio - true, axis=1)
    assert (err <= 0.03 * dist + 0.02).all()
    yaw_err = [
        math.remainder(quaternion_xyzw_to_yaw(f.local_xyzw) - (f.state.yaw - s0.yaw), 2 * math.pi)
        for f in traj
    ]
    assert np.abs(yaw_err).max() < math.radians(3.0)
    assert 0.12 < dist[-1] / (len(traj) - 1) < 0.3  # about 0.2 m per 4 Hz frame: 5-frame waypoints ~1 m apart
    assert all(np.all(np.abs(f.joystick) <= 1.0) for f in traj)
    world = scene.world
    assert not any(world.collides(Footprint(f.state.x, f.state.y, f.state.yaw), f.walker_clock) for f in traj)
    # the route file: the map's route points (each off the walked lane by its map error), then the goal
    lats, lons, walked = route_points(scene, traj)
    e, n = scene.plane.to_east_north(np.array(lats), np.array(lons))
    assert len(lats) >= 2
    lo, hi = cfg.route.map_error_m
    off = walked.distance(np.stack([e, n], -1))
    assert (off <= hi + 1e-6).all()
    np.testing.assert_allclose([e[-1], n[-1]], walked.points[-1] + scene.goal_error, atol=1e-6)
    assert lo - 1e-6 <= np.hypot(*scene.goal_error) <= hi + 1e-6


def test_route_points_sit_at_turns_and_at_most_a_gap_apart():
    route = RoutePath([(0.0, 0.0), (25.0, 0.0), (25.0, 8.0)])
    np.testing.assert_allclose(route.route_point_s(10.0), [25 / 3, 50 / 3, 25.0])
    np.testing.assert_allclose(route.route_point_s(0.0), [25.0])
    np.testing.assert_allclose(route.point_at(route.route_point_s(0.0)), [[25.0, 0.0]])
    cut = route.truncated(29.0)
    np.testing.assert_allclose(cut.points, [[0, 0], [25, 0], [25, 4]])
    assert cut.surfaces == route.surfaces


def test_people_wait_for_the_robot_then_turn_back():
    walker = Walker((0.0, -6.0), (0.0, 6.0), speed=1.0, phase_m=0.0)  # walks north through the origin
    crowd = Crowd([walker], CrowdConfig(max_wait_s=2.0))
    robot = (0.0, 0.0)
    ys = []
    for _ in range(200):  # 10 s at 20 Hz, the robot standing in its way
        crowd.step(0.05, robot)
        ys.append(walker.position(crowd.clock[0])[1])
    ys = np.array(ys)
    assert ys.max() < -CrowdConfig().personal_space_m  # it stops outside its personal space
    assert ys[-1] < ys.max() - 1.0  # gave up and walked back
    world = World(walkers=[walker])
    assert world.clearance([[0.0, 0.0]], crowd.clock)[0] > 0.5
