"""The world where the camera decides: map route points, walkway lanes, obstacles, an operator who sees,
timed occlusions, and the refusal of options that make no sense."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from seqdeepipc import cli
from seqdeepipc.data import layout
from seqdeepipc.data.check import route_geometry
from seqdeepipc.data.route import Route
from seqdeepipc.navigation import geo
from seqdeepipc.synthetic.camera import CameraConfig
from seqdeepipc.synthetic.campus import CampusConfig
from seqdeepipc.synthetic.realism import CloseOccluders, CloseOcclusion, RealismConfig, parse_overrides
from seqdeepipc.synthetic.robot import Go2Kinematics, Teleoperator, start_state
from seqdeepipc.synthetic.routes import RouteConfig, RoutePath, make_route, map_route_points
from seqdeepipc.synthetic.scene import (
    BICYCLE,
    PERSON,
    POLE,
    ROAD,
    SIDEWALK,
    TERRAIN,
    Footprint,
    PrimitiveBuilder,
)
from seqdeepipc.synthetic.world import Crowd, CrowdConfig, Walker, World, add_person
from seqdeepipc.synthetic.writer import (
    GENERATOR_VERSION,
    SyntheticConfig,
    generate,
    make_route_scene,
    route_points,
    simulate,
)

CFG = SyntheticConfig()
FRAMES = 200


@pytest.fixture(scope="module")
def walks():
    """Four simulated routes, two of the training split and two of the test split (no rendering): (scene,
    trajectory)."""
    return [
        (scene, simulate(scene, FRAMES, CFG))
        for scene in (
            make_route_scene(7, split, i, FRAMES, CFG) for split in ("train", "test") for i in range(2)
        )
    ]


# ------------------------------------------------------------------------------------------ route points
def test_route_points_mark_the_junctions_at_most_a_spacing_apart_with_the_map_error():
    rng = np.random.default_rng(0)
    cfg = RouteConfig()
    for _ in range(20):
        route = make_route(rng, 120.0, cfg)
        s, xy = map_route_points(route, rng, cfg)
        assert set(np.round(route.turn_s, 6)) <= set(np.round(s, 6))  # every junction has one
        gaps = np.diff(np.r_[0.0, s, route.length])
        assert gaps.max() <= cfg.rp_max_spacing_m + 1e-6
        err = np.hypot(*(xy - route.point_at(s)).T)
        assert (err >= cfg.map_error_m[0] - 1e-9).all() and (err <= cfg.map_error_m[1] + 1e-9).all()


def test_map_error_is_a_parameter_and_zero_gives_the_lane_points():
    rng = np.random.default_rng(1)
    route = make_route(rng, 80.0)
    s, xy = map_route_points(route, rng, dataclasses.replace(RouteConfig(), map_error_m=(0.0, 0.0)))
    np.testing.assert_allclose(xy, route.point_at(s))


def test_route_points_are_sparse_and_the_walk_is_not_their_polyline(walks):
    spacing, off = [], []
    for scene, traj in walks:
        lats, lons, walked = route_points(scene, traj)
        e, n = scene.plane.to_east_north(np.array(lats), np.array(lons))
        start = np.array([[traj[0].state.x, traj[0].state.y]])
        poly = np.vstack([start, np.stack([np.atleast_1d(e), np.atleast_1d(n)], -1)])
        step = np.hypot(*np.diff(poly, axis=0).T)
        spacing += list(step[step > 1e-3])
        walk = np.array([[f.state.x, f.state.y] for f in traj])
        off += list(RoutePath(poly[np.r_[True, step > 1e-3]]).distance(walk))
    assert np.median(spacing) >= 15.0  # the Must show measures >= 20 m on 23 routes; 4 here (21 m)
    assert np.median(off) >= 0.4


def test_every_route_point_is_popped_with_the_synthetic_data_config(walks):
    """The synthetic data config pops route points within rp_close (> the largest map error)."""
    from omegaconf import OmegaConf

    from seqdeepipc.config import config_dir

    rp_close = float(OmegaConf.load(config_dir("train") / "data" / "synthetic.yaml")["rp_close"])
    assert rp_close > CFG.route.map_error_m[1]
    for scene, traj in walks:
        lats, lons, _ = route_points(scene, traj)
        tracker = geo.RouteTracker(lats, lons, rp_close)
        for f in traj:
            tracker.update(*f.latlon, 0.0)
        assert tracker.remaining == 1  # only the goal left


def test_route_geometry_from_the_files(tmp_path):
    root = tmp_path / "d"
    generate(root, (1, 0, 0), 60, (32, 18), seed=2, progress=False)
    route = Route.load(next((root / "train_routes").iterdir()))
    spacing, off = route_geometry(route)
    assert spacing.size >= 1 and (spacing > 0).all()
    assert off.shape == (60,) and np.isfinite(off).all()
    meta = layout.read_metadata(root)
    assert meta["generator_version"] == GENERATOR_VERSION == 3
    for part, name in (("route", "rp_max_spacing_m"), ("route", "map_error_m"), ("campus", "obstacles_per_100m"),
                       ("campus", "sidewalk_lane_fraction"), ("teleop", "sight_range_m"), ("crowd", "contact_m")):  # fmt: skip
        assert name in meta["config"][part]
    assert "near_factor" in meta["config"]["realism"]["close_occlusion"]
    assert "walkway_obstacles" in meta["route_summaries"][0]


# ------------------------------------------------------------------------------------------ walkways
def _stretch_scene(surface: str, seed: int = 0):
    """A scene whose route's first stretch is on ``surface``."""
    for index in range(60):
        scene = make_route_scene(seed, "train", index, FRAMES, CFG)
        if scene.route.surfaces[0] == surface:
            return scene
    raise AssertionError(f"no route starting on {surface}")


def test_sidewalk_lane_keeps_left_by_the_campus_rule():
    scene = _stretch_scene("sidewalk")
    s = np.linspace(2.0, scene.route.turn_s[0] - 2.0, 5) if len(scene.route.turn_s) else np.array([2.0, 5.0])
    xy = scene.route.point_at(s)
    cls, idx, _, across = scene.world.ground_info(xy[:, 0], xy[:, 1])
    assert (cls == SIDEWALK).all()
    for k, a in zip(idx, across):
        strip = scene.world.strips[k]
        # the strip runs along the lane: its left edge is at +half_width
        share = (strip.half_width - a) / (2 * strip.half_width)
        assert share == pytest.approx(CFG.campus.sidewalk_lane_fraction, abs=1e-6)


def test_road_lane_runs_a_fixed_distance_inside_the_right_edge():
    scene = _stretch_scene("road")
    xy = scene.route.point_at(np.array([3.0, 6.0]))
    cls, idx, _, across = scene.world.ground_info(xy[:, 0], xy[:, 1])
    assert (cls == ROAD).all()
    for k, a in zip(idx, across):
        # the strip runs along the lane: its right edge is at -half_width
        assert scene.world.strips[k].half_width + a == pytest.approx(CFG.campus.road_edge_offset_m, abs=1e-6)


def test_grass_path_winds_is_labelled_sidewalk_and_meets_the_junctions():
    scene = _stretch_scene("grass")
    route = scene.route
    end = route.turn_s[0] if len(route.turn_s) else route.length
    a, b = route.point_at(0.0), route.point_at(end)
    chord = RoutePath(np.array([a, b]))
    s = np.linspace(0.5, end - 0.5, 40)
    dev = chord.distance(route.point_at(s))
    assert dev.max() > 0.2  # it winds
    assert dev.max() <= CFG.route.grass_wind_amplitude_m[1] + 1e-6
    lane = route.point_at(s)
    assert (scene.world.ground_class(lane[:, 0], lane[:, 1]) == SIDEWALK).all()  # the worn path
    assert scene.world.on_rough(lane[:, 0], lane[:, 1]).all()  # walked like grass
    u = (b - a) / np.linalg.norm(b - a)
    beside = lane + np.array([-u[1], u[0]]) * 1.5 + 0.0
    assert (scene.world.ground_class(beside[:, 0], beside[:, 1]) != SIDEWALK).any()


# ------------------------------------------------------------------------------------------ obstacles
def test_obstacle_density_follows_the_option_and_each_has_its_cityscapes_id():
    cfg = CFG
    counts, travel = [], []
    for index in range(12):
        scene = make_route_scene(3, "train", index, FRAMES, cfg)
        counts.append(scene.world.walkway_obstacles)
        travel.append(FRAMES / cfg.frame_rate_hz * cfg.teleop.cruise_speed_mps[1])
    expected = cfg.campus.obstacles_per_100m * np.sum(travel) / 100.0
    assert 0.6 * expected <= np.sum(counts) <= 1.2 * expected  # placement may refuse a few
    none = dataclasses.replace(cfg, campus=dataclasses.replace(cfg.campus, obstacles_per_100m=0.0))
    assert make_route_scene(3, "train", 0, FRAMES, none).world.walkway_obstacles == 0
    # on the lane: bins (255, Cityscapes 'dynamic'), bollards (pole), bicycles, people
    scene = make_route_scene(3, "train", 0, FRAMES, cfg)
    p = scene.world.static
    on_lane = scene.route.distance(p.center[:, :2]) < 1.0
    assert set(np.unique(p.cls[on_lane & (p.zmin < 0.45)])) <= {layout.IGNORE_ID, POLE, BICYCLE, PERSON}


def test_a_bin_on_the_lane_is_labelled_ignore_in_the_camera_view():
    from seqdeepipc.synthetic import Camera, mounted_camera_pose

    pb = PrimitiveBuilder()
    pb.box(4.0, 0.0, 0.0, 1.0, 0.55, 0.55, 0.0, layout.IGNORE_ID, (0.2, 0.3, 0.2))
    cam = Camera(CameraConfig(width=64, height=36))
    world = World(pb.build(), camera=cam)
    _, _, seg = world.render(mounted_camera_pose(cam.cfg, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert seg[18:, 30:34].max() == layout.IGNORE_ID and (seg[:, :5] != layout.IGNORE_ID).all()


def _walk(world: World, route: RoutePath, seconds: float, cfg=None):
    kin = Go2Kinematics()
    op = Teleoperator(world, route, cfg, rng=np.random.default_rng(0), dt=0.05)
    s = start_state(route)
    log = []
    for k in range(int(seconds / 0.05)):
        joy = op.step(s, k * 0.05)
        log.append((s, joy, op))
        s = kin.step(s, joy, 0.05)
    return log


def test_operator_passes_on_the_free_side_and_stops_when_boxed_in():
    route = RoutePath([(0.0, 0.0), (30.0, 0.0)])
    pb = PrimitiveBuilder()
    pb.box(10.0, 0.1, 0.0, 1.0, 0.55, 0.55, 0.0, layout.IGNORE_ID, (0.2, 0.2, 0.2))  # a bin on the lane
    pb.box(10.0, 1.6, 0.0, 1.2, 4.0, 0.3, 0.0, 3, (0.6, 0.6, 0.6))  # a wall on its left
    world = World(pb.build())
    log = _walk(world, route, 30.0)
    assert not any(world.collides(Footprint(st.x, st.y, st.yaw)) for st, _, _ in log)
    beside = [st.y for st, _, _ in log if 9.5 < st.x < 10.5]
    assert beside and max(beside) < -0.5  # passed on the right, the free side
    assert log[-1][0].x > 20.0
    # walls on both sides: no room, so it stops short of the bin
    pb.box(10.0, -1.6, 0.0, 1.2, 4.0, 0.3, 0.0, 3, (0.6, 0.6, 0.6))
    boxed = World(pb.build())
    log = _walk(boxed, route, 30.0)
    assert not any(boxed.collides(Footprint(st.x, st.y, st.yaw)) for st, _, _ in log)
    assert max(st.x for st, _, _ in log) < 10.0 - 0.3 - 0.35
    assert np.mean([j[1] for _, j, _ in log[-100:]]) < 0.05


def test_operator_knows_only_what_the_camera_has_shown_him():
    pb = PrimitiveBuilder()
    add_person(pb, 5.0, 0.0, 1.7, (1, 0, 0), (0, 0, 1))  # ahead
    add_person(pb, -3.0, 0.0, 1.7, (1, 0, 0), (0, 0, 1))  # behind
    add_person(pb, 30.0, 0.0, 1.7, (1, 0, 0), (0, 0, 1))  # ahead, out of sight range
    world = World(pb.build())
    op = Teleoperator(world, RoutePath([(0.0, 0.0), (40.0, 0.0)]), rng=np.random.default_rng(0))
    known = op.known_obstacles(start_state(op.route), 0.0)
    assert op.fov_deg == world.camera.cfg.hfov_deg
    np.testing.assert_allclose(np.unique(known.center[:, 0]), [5.0])
    # remembered for sight_memory_s after it leaves the view, then forgotten
    turned = dataclasses.replace(start_state(op.route), yaw=math.pi)
    op._now += op.cfg.sight_memory_s - 0.1
    assert len(op.known_obstacles(turned, 0.0).select(op.known_obstacles(turned, 0.0).center[:, 0] == 5.0))
    op._now += 0.2
    assert 5.0 not in op.known_obstacles(turned, 0.0).center[:, 0]


def test_walkers_who_do_not_yield_walk_on_until_contact():
    def closest(yields: bool) -> float:
        walker = Walker((0.0, -6.0), (0.0, 6.0), speed=1.0, yields=yields)
        crowd = Crowd([walker], CrowdConfig())
        ys = []
        for _ in range(100):
            crowd.step(0.05, (0.0, 0.0))
            ys.append(walker.position(crowd.clock[0])[1])
        return -max(ys)

    # a walker stops when the point look_ahead_s ahead of him comes within his space of the robot
    c, step = CrowdConfig(), 1.0 * 0.05
    assert closest(True) == pytest.approx(c.personal_space_m + c.look_ahead_s * 1.0, abs=step + 1e-9)
    assert closest(False) == pytest.approx(c.contact_m + c.look_ahead_s * 1.0, abs=step + 1e-9)


# ------------------------------------------------------------------------------------------ occlusions
def test_occluders_start_near_factor_times_more_often_near_people_and_junctions():
    cfg = CloseOcclusion(probability_per_frame=0.02, near_factor=4.0)

    def starts(near: bool) -> tuple[int, list[int]]:
        occ = CloseOccluders(cfg, np.random.default_rng(5))
        n, lengths, prev, run = 0, [], None, 0
        for _ in range(20000):
            cur = occ.step(near)
            if cur is not None and cur is not prev:
                n += 1
                if run:
                    lengths.append(run)
                run = 0
            run += cur is not None
            prev = cur
        return n, lengths

    far, lengths = starts(False)
    near, _ = starts(True)
    assert 3.0 < near / far < 5.0
    assert set(lengths) <= {1, 2, 3}


def test_generated_frames_near_people_or_junctions_are_counted(walks):
    scene, traj = walks[0]
    assert any(f.junction_m < 8.0 for f in traj) and all(f.junction_m >= 0 for f in traj)
    assert all(math.isfinite(f.person_m) or not len(scene.world.walkers) for f in traj)


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "part, change, option",
    [
        ("route", {"rp_max_spacing_m": -5.0}, "route.rp_max_spacing_m"),
        ("route", {"map_error_m": (-1.0, 2.0)}, "route.map_error_m"),
        ("route", {"map_error_m": (1.0, 25.0)}, "route.map_error_m"),
        ("campus", {"obstacles_per_100m": 40.0}, "campus.obstacles_per_100m"),
        ("realism", None, "realism.close_occlusion.near_factor"),
    ],
)
def test_options_that_make_no_sense_are_refused_with_the_option_named(part, change, option, tmp_path):
    if part == "realism":
        cfg = dataclasses.replace(
            CFG,
            realism=dataclasses.replace(RealismConfig(), close_occlusion=CloseOcclusion(near_factor=200.0)),
        )
    else:
        cfg = dataclasses.replace(CFG, **{part: dataclasses.replace(getattr(CFG, part), **change)})
    with pytest.raises(ValueError, match=option.replace(".", r"\.")):
        cfg.check()
    with pytest.raises(ValueError, match=option.replace(".", r"\.")):
        generate(tmp_path / "x", (1, 0, 0), 5, (16, 9), progress=False, config=cfg)
    assert not (tmp_path / "x" / "train_routes").exists()


def test_cli_set_applies_and_refuses_world_options(tmp_path, capsys):
    out = tmp_path / "d"
    assert cli.run("synthetic", [f"out={out}", "routes=1,0,0", "frames=5", "size=9x16", "progress=false",
                   "world.route.rp_max_spacing_m=50", "world.campus.obstacles_per_100m=2"]) == 0  # fmt: skip
    cfg = layout.read_metadata(out)["config"]
    assert cfg["route"]["rp_max_spacing_m"] == 50.0 and cfg["campus"]["obstacles_per_100m"] == 2.0
    assert cli.run("synthetic", [f"out={tmp_path / 'e'}", "routes=1,0,0", "frames=5", "size=9x16",
                   "world.route.map_error_m=1,25"]) == 2  # fmt: skip
    assert "route.map_error_m" in capsys.readouterr().err
    assert (
        cli.run("synthetic", [f"out={tmp_path / 'e'}", "routes=1,0,0", "frames=5", "world.campus.nope=1"])
        == 2
    )
    assert "unknown field" in capsys.readouterr().err


def test_campus_defaults_pass_their_checks_and_the_world_is_deterministic_per_seed():
    CampusConfig().check()
    a, b = make_route_scene(4, "val", 0, FRAMES, CFG), make_route_scene(4, "val", 0, FRAMES, CFG)
    np.testing.assert_array_equal(a.route_point_xy, b.route_point_xy)
    np.testing.assert_array_equal(a.world.static.center, b.world.static.center)
    c = make_route_scene(5, "val", 0, FRAMES, CFG)
    assert not np.array_equal(a.route_point_xy, c.route_point_xy)
    assert TERRAIN != SIDEWALK


# ------------------------------------------------------------------------------------------ pictures
def test_class_index_maps_train_ids_and_the_unlabelled_bin():
    from seqdeepipc.data.layout import CLASS_NAMES, IGNORE_ID, class_index

    np.testing.assert_array_equal(class_index(np.array([0, 11, 18, IGNORE_ID])), [1, 12, 19, 0])
    assert CLASS_NAMES[int(class_index(11))] == "person"


def test_map_figure_draws_the_map_and_the_sidestep_and_finds_the_walkway_obstacles(tmp_path):
    from seqdeepipc.data.layout import IGNORE_ID
    from seqdeepipc.synthetic.map_figure import (
        WALKWAY_OBSTACLE_IDS,
        draw,
        label_image,
        walkway_obstacles,
    )

    scene = make_route_scene(0, "train", 1, FRAMES, CFG)
    found = walkway_obstacles(scene)
    p = scene.world.static
    assert len(found) and np.isin(p.cls[found], WALKWAY_OBSTACLE_IDS).all()
    assert (scene.route.distance(p.center[found, :2]) < 1.5).all()
    assert (label_image(np.array([[IGNORE_ID, 0]])) == [[[0, 0, 0], [128, 64, 128]]]).all()
    paths = draw(0, "train", 1, 30, 96, tmp_path)
    assert [q.name for q in paths] == ["world_map.png", "sidestep.png"] and all(
        q.stat().st_size > 5000 for q in paths
    )


def test_world_option_refusals_say_world_and_realism_ones_realism():
    with pytest.raises(ValueError, match=r"^world option route\.rp_max_spacing_m must be a positive spacing"):
        SyntheticConfig().with_options(["route.rp_max_spacing_m=-5"]).check()
    with pytest.raises(
        ValueError, match=r"^realism option realism\.close_occlusion\.near_factor must be at most"
    ):
        parse_overrides(["close_occlusion.near_factor=200"]).check(4.0)


# ------------------------------------------------------------------------------------------ versions
def test_a_version_2_dataset_with_dense_route_points_still_loads_into_windows(tmp_path):
    from seqdeepipc.data.check import check_root
    from seqdeepipc.data.datamodule import Go2DataModule

    root = tmp_path / "v2"
    generate(root, (1, 1, 1), 40, (64, 36), seed=2, progress=False)
    meta = layout.read_metadata(root)
    meta["generator_version"] = 2
    for key in ("rp_max_spacing_m", "map_error_m", "goal_clearance_m"):  # fields version 2 did not have
        del meta["config"]["route"][key]
    layout.write_yaml(root / layout.METADATA_FILE, meta)
    for split in ("train", "val", "test"):  # version 2's route file: a point every few metres of the walk
        for route_dir in sorted(layout.split_dir(root, split).iterdir()):
            lats, lons = layout.read_routepoints(route_dir)
            dense_lat = np.linspace(lats[0], lats[-1], 8).tolist()
            dense_lon = np.linspace(lons[0], lons[-1], 8).tolist()
            layout.write_routepoints(route_dir, dense_lat, dense_lon)
    report = check_root(root, quick=True)
    assert report.usable, report.problems
    dm = Go2DataModule(root, seq_len=2, batch_size=4, num_workers=0, input_size=(16, 32), cache="none")
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["route_points"].shape == (4, 2, 2) and torch.isfinite(batch["route_points"]).all()


def test_the_share_of_walkers_who_yield_follows_walker_yield_prob():
    def share(p: float) -> tuple[float, int]:
        cfg = dataclasses.replace(CFG, campus=dataclasses.replace(CFG.campus, walker_yield_prob=p))
        walkers = [w for i in range(16) for w in make_route_scene(5, "train", i, 40, cfg).world.walkers]
        return float(np.mean([w.yields for w in walkers])), len(walkers)

    half, n = share(CFG.campus.walker_yield_prob)
    assert n >= 30 and abs(half - CFG.campus.walker_yield_prob) <= 3 * math.sqrt(0.25 / n)  # binomial 3 sigma
    assert share(0.0)[0] == 0.0 and share(1.0)[0] == 1.0
