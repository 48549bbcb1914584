"""Sensor realism: each effect's statistics against its configured numbers, clean labels, determinism,
refusal of options that make no sense, and the version-1 output when the effects are off."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from seqdeepipc import cli
from seqdeepipc.data import layout
from seqdeepipc.synthetic import CameraConfig, CameraPose, SyntheticConfig, generate, make_route_scene
from seqdeepipc.synthetic.realism import (
    LOW_TEXTURE_CLASSES,
    AutoExposure,
    CloseOccluders,
    CloseOcclusion,
    DepthFlicker,
    DepthHoles,
    ExposureSwings,
    MotionBlur,
    RealismConfig,
    SensorRealism,
    blur_kernel,
    edge_mask,
    flicker_range,
    hole_mask,
    motion_blur,
    parse_overrides,
)
from seqdeepipc.synthetic.scene import ROAD, TERRAIN
from seqdeepipc.synthetic.sensors import (
    GnssConfig,
    GnssModel,
    GnssOutage,
    LocalTangentPlane,
    TallBuilding,
)
from seqdeepipc.synthetic.writer import GENERATOR_VERSION

TINY = dict(routes=(1, 0, 1), frames=8, size=(64, 36), seed=1, progress=False)


# ------------------------------------------------------------------------------------------ depth holes
def test_holes_take_the_configured_fraction_likelier_on_low_texture_and_change_every_frame():
    cfg = DepthHoles(fraction=0.10, low_texture_weight=3.0, edge_weight=1.0)
    seg = np.full((144, 256), TERRAIN, np.uint8)
    seg[:, :128] = ROAD
    valid = np.ones(seg.shape, bool)
    valid[:20] = False  # sky: no depth to lose
    edges = np.zeros(seg.shape, bool)
    rng = np.random.default_rng(0)
    masks = [hole_mask(cfg, valid, seg, edges, rng) for _ in range(20)]
    shares = [m[valid].mean() for m in masks]
    assert abs(np.mean(shares) - 0.10) < 0.002  # exact in expectation, ranks make each frame close
    assert not any(m[~valid].any() for m in masks)
    road = np.mean([m[valid & (seg == ROAD)].mean() for m in masks])
    grass = np.mean([m[valid & (seg == TERRAIN)].mean() for m in masks])
    assert abs(road / grass - 3.0) < 0.3  # probabilities 0.15 and 0.05
    assert (masks[0] != masks[1]).mean() > 0.1  # redrawn: holes flicker from frame to frame
    # holes come in patches: a hole's right neighbour is far more often a hole than the base rate
    m = masks[0]
    assert (m[:, 1:] & m[:, :-1]).sum() / m[:, :-1].sum() > 0.5


def test_edges_are_likelier_holes_and_the_probabilities_never_exceed_one():
    seg = np.full((60, 80), TERRAIN, np.uint8)
    rng_m = np.full(seg.shape, 5.0, np.float32)
    rng_m[:, 40:] = 2.0  # a depth edge at column 40
    edges = edge_mask(rng_m, seg)
    np.testing.assert_array_equal(np.nonzero(edges.any(0))[0], np.arange(38, 42))  # grown by a pixel
    cfg = DepthHoles(fraction=0.5, edge_weight=4.0)  # 4 x 0.5 > 1: clipped, the rest rescaled
    masks = [
        hole_mask(cfg, np.ones(seg.shape, bool), seg, edges, np.random.default_rng(s)) for s in range(10)
    ]
    assert abs(np.mean([m.mean() for m in masks]) - 0.5) < 0.01
    assert np.mean([m[edges].mean() for m in masks]) > 0.99


def test_the_classes_called_low_texture_are_the_plain_surfaces():
    from seqdeepipc.synthetic.scene import BUILDING, SIDEWALK, WALL

    assert set(LOW_TEXTURE_CLASSES) == {ROAD, SIDEWALK, BUILDING, WALL}


# ------------------------------------------------------------------------------------------ flicker
def test_flicker_has_the_range_squared_std_is_smooth_in_space_and_fresh_every_frame():
    cfg = DepthFlicker(k_per_m=1.0 / 600.0)
    rng = np.random.default_rng(0)
    for r in (3.0, 15.0):
        flat = np.full((144, 256), r, np.float32)
        errors = np.stack([flicker_range(cfg, flat, rng) - r for _ in range(30)])
        assert abs(errors.std() / (cfg.k_per_m * r * r) - 1.0) < 0.1
        between = errors[1:] - errors[:-1]
        assert abs(between.std() / (math.sqrt(2) * cfg.k_per_m * r * r) - 1.0) < 0.1  # independent frames
        e = errors[0]
        assert np.corrcoef(e[:, 1:].ravel(), e[:, :-1].ravel())[0, 1] > 0.95  # patches, not pixel noise
    sky = np.full((4, 4), np.inf, np.float32)
    assert np.isposinf(flicker_range(cfg, sky, rng)).all()


# ------------------------------------------------------------------------------------------ motion blur
def test_blur_kernel_is_a_normalised_segment_of_the_configured_length():
    k = blur_kernel(6.0, 0.0)
    assert abs(k.sum() - 1.0) < 1e-6
    cols = k.sum(0)
    assert np.isclose((cols * np.arange(len(cols))).sum(), (len(cols) - 1) / 2)  # centred
    assert k.sum(1).argmax() == k.shape[0] // 2 and k[k.shape[0] // 2].sum() > 0.999  # horizontal only
    var = (cols * (np.arange(len(cols)) - (len(cols) - 1) / 2) ** 2).sum()
    assert abs(var - (36.0 / 12.0 + 1.0 / 6.0)) < 0.05  # box of length L: L^2/12 (+ bilinear spread)


def test_turning_blurs_an_edge_by_yaw_rate_x_exposure_x_focal_length():
    cfg = MotionBlur(exposure_s=1.0 / 60.0, readout_s=0.0)
    img = np.zeros((40, 200, 3), np.float32)
    img[:, 100:] = 1.0
    fx = fy = 500.0
    for yaw_rate in (0.6, 1.2):  # 5 and 10 px
        row = motion_blur(cfg, img, yaw_rate, 0.0, fx, fy)[20, :, 0]
        length = yaw_rate * cfg.exposure_s * fx
        width = np.sum((row > 0.02) & (row < 0.98))  # the ramp of a box blur is L px wide
        assert abs(width - length) <= 1.5
        assert abs(row.sum() - img[20, :, 0].sum()) < 0.5  # brightness is kept
    np.testing.assert_array_equal(motion_blur(cfg, img, 0.0, 0.0, fx, fy), img)


def test_the_rolling_shutter_shears_the_image_by_yaw_rate_x_readout():
    cfg = MotionBlur(exposure_s=0.0, readout_s=0.02)
    img = np.zeros((101, 200, 1), np.float32)
    img[:, 100:] = 1.0
    out = motion_blur(cfg, img, 1.0, 0.0, 500.0, 500.0)
    edge = [np.interp(0.5, out[v, :, 0] if out.ndim == 3 else out[v], np.arange(200)) for v in (0, 100)]
    assert abs((edge[1] - edge[0]) - 1.0 * 500.0 * 0.02) < 0.5  # 10 px from the top row to the bottom


# ------------------------------------------------------------------------------------------ exposure
def test_exposure_swings_start_at_the_configured_rate_with_the_configured_size_and_decay():
    cfg = AutoExposure(swing_rate_per_s=0.5, swing_ev=(0.5, 1.0), adapt_tau_s=0.6)
    swings = ExposureSwings(cfg, 4.0, np.random.default_rng(0))
    ev = np.array([swings.step() for _ in range(20000)])
    jumps = np.diff(np.concatenate([[0.0], ev])) - (swings.decay - 1.0) * np.concatenate([[0.0], ev[:-1]])
    starts = np.abs(jumps) > 1e-9
    expected = 20000 * (1.0 - math.exp(-0.5 / 4.0))
    assert abs(starts.sum() - expected) < 4 * math.sqrt(expected)
    sizes = np.abs(jumps[starts])
    assert sizes.min() >= 0.5 - 1e-9 and sizes.max() <= 1.0 + 1e-9
    assert abs(np.mean(jumps[starts] > 0) - 0.5) < 0.05  # brighter and darker alike
    assert math.isclose(swings.decay, math.exp(-1.0 / (4.0 * 0.6)))


# ------------------------------------------------------------------------------------------ occlusion
def test_close_occluders_start_with_the_configured_probability_last_and_cover_as_configured():
    cfg = CloseOcclusion(probability_per_frame=0.05, frames=(1, 3), cover=(0.2, 0.6), distance_m=(0.3, 1.0))
    occ = CloseOccluders(cfg, np.random.default_rng(0))
    seen, ages = [], []
    for _ in range(6000):
        seen.append(occ.step())
        ages.append(None if seen[-1] is None else seen[-1].age)  # the occluder object ages in place
    episodes, run = [], 0
    for o, age in zip(seen, ages):
        if o is not None and age == 0:
            if run:
                episodes.append(run)
            run = 1
        elif o is not None:
            run += 1
        elif run:
            episodes.append(run)
            run = 0
    assert set(episodes) <= {1, 2, 3} and len(set(episodes)) == 3
    free_frames = sum(o is None for o in seen)
    assert abs(len(episodes) - 0.05 * (free_frames + len(episodes))) < 4 * math.sqrt(0.05 * 6000)
    for o in {id(o): o for o in seen if o is not None}.values():
        assert 0.2 <= o.cover <= 0.6 and 0.3 <= o.distance_m <= 1.0
        img = np.zeros((72, 128, 3), np.float32)
        rng_m = np.full((72, 128), 8.0, np.float32)
        o.age, o.start_u = 0, 0.5  # in the middle of the view, not cut by the image's edge
        mask = occ.paint(o, img, rng_m)
        if o.kind == "person":  # a band: its widest row is the configured share of the width
            assert abs(mask.sum(1).max() / 128 - o.cover) < 2.5 / 128
        assert np.all(np.abs(rng_m[mask] / o.distance_m - 1.0) < 0.2) and np.all(rng_m[~mask] == 8.0)


# ------------------------------------------------------------------------------------------ GNSS
def _gnss(outage: GnssOutage, blocked: bool = False):
    plane = LocalTangentPlane(34.7, 137.41)
    buildings = [TallBuilding(0.0, 0.0, 10.0, 10.0, 0.0, 25.0)] if blocked else []
    return GnssModel(GnssConfig(), np.random.default_rng(0), plane, buildings, outage=outage,
                     outage_rng=np.random.default_rng(1))  # fmt: skip


def test_gnss_outages_repeat_the_last_fix_for_the_configured_durations_more_often_near_buildings():
    outage = GnssOutage(open_rate_per_s=0.02, blocked_rate_per_s=0.2, duration_s=(2.0, 6.0))
    for blocked, rate in ((False, 0.02), (True, 0.2)):
        g = _gnss(outage, blocked)
        fixes, modes = [], []
        for k in range(8000):
            fixes.append(g.measure(k * 0.25, 12.0 if blocked else 500.0, 0.0))
            modes.append(g.last_mode)
        modes = np.array(modes)
        out = modes == "outage"
        starts = np.nonzero(out[1:] & ~out[:-1])[0] + 1
        lengths = [np.argmax(~out[s:]) for s in starts[:-1]]
        assert min(lengths) >= 8  # 2-6 s at 4 Hz; one may follow another at once, so longer runs happen
        assert np.median(lengths) <= 24
        assert all(fixes[s + j] == fixes[s - 1] for s, n in zip(starts[:-1], lengths) for j in range(n))
        expected = rate * 2000 * (1 - out.mean())  # starts per second of time not in an outage
        assert abs(len(starts) - expected) < 0.1 * expected + 4 * math.sqrt(expected)


def test_outages_leave_the_other_gnss_draws_unchanged():
    on = _gnss(GnssOutage(open_rate_per_s=0.2))
    off = _gnss(GnssOutage(enabled=False))
    a, b, modes = [], [], []
    for k in range(400):
        a.append(on.measure(k * 0.25, 500.0 + 0.2 * k, 0.0))
        modes.append(on.last_mode)
        b.append(off.measure(k * 0.25, 500.0 + 0.2 * k, 0.0))
    fresh = [i for i, m in enumerate(modes) if m != "outage"]
    assert len(fresh) < 400 and all(a[i] == b[i] for i in fresh)


# ------------------------------------------------------------------------------------------ options
@pytest.mark.parametrize(
    "item, message",
    [
        (
            "depth_flicker.k_per_m=-0.01",
            "realism option realism.depth_flicker.k_per_m must be >= 0, got -0.01",
        ),
        (
            "motion_blur.exposure_s=0.3",
            "realism option realism.motion_blur.exposure_s must be in [0, 0.25) s",
        ),
        (
            "close_occlusion.probability_per_frame=1.5",
            "realism.close_occlusion.probability_per_frame must be a probability",
        ),
        ("depth_holes.fraction=-0.1", "realism.depth_holes.fraction must be in [0, 1)"),
        ("auto_exposure.swing_ev=1.0,0.5", "realism.auto_exposure.swing_ev must be a pair (low, high)"),
        ("gnss_outage.duration_s=-1,2", "realism.gnss_outage.duration_s must be a pair (low, high)"),
    ],
)
def test_options_that_make_no_sense_are_refused_naming_the_option(tmp_path, item, message):
    cfg = SyntheticConfig(realism=parse_overrides([item]))
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        generate(tmp_path / "d", config=cfg, **TINY)
    assert not (tmp_path / "d" / layout.METADATA_FILE).exists()


def test_the_cli_reads_realism_options_and_refuses_unknown_ones(tmp_path, capsys):
    assert cli.run("synthetic", [f"out={tmp_path / 'x'}", "effects.motion_blur.exposure_s=0.5"]) == 2
    assert (
        "effects: realism option realism.motion_blur.exposure_s must be in [0, 0.25) s"
        in capsys.readouterr().err
    )
    assert cli.run("synthetic", [f"out={tmp_path / 'x'}", "effects.lens_flare=off"]) == 2
    assert "EFFECT one of ['depth_holes'" in capsys.readouterr().err
    assert cli.run("synthetic", [f"out={tmp_path / 'x'}", "effects.depth_holes.size=3"]) == 2
    assert (
        "realism option depth_holes.size: unknown field; depth_holes has ['enabled'"
        in capsys.readouterr().err
    )
    cfg = parse_overrides(
        ["none", "depth_holes=on", "depth_holes.fraction=0.2", "close_occlusion.frames=2,4"]
    )
    assert cfg.enabled() == {n: n == "depth_holes" for n in RealismConfig.effects()}
    assert cfg.depth_holes.fraction == 0.2 and cfg.close_occlusion.frames == (2, 4)
    assert parse_overrides(["all"]) == RealismConfig()


# ------------------------------------------------------------------------------------------ pipeline
def test_with_the_camera_effects_off_a_capture_is_exactly_world_render():
    cfg = SyntheticConfig(camera=CameraConfig(width=64, height=36))
    scene = make_route_scene(2, "train", 0, 20, cfg)
    pose = CameraPose.from_euler(0.0, 0.0, 0.45, float(scene.route.heading_at(0.0)))
    ref = scene.world.render(pose, rng=np.random.default_rng(5), exposure=1.1)
    sensor = SensorRealism(RealismConfig.off(), 4.0, scene.realism_seed)
    got = sensor.capture(scene.world, scene.world.camera, pose, 0.0, np.random.default_rng(5), 1.1, 0.8, 0.2)
    for x, y in zip(ref, got):
        np.testing.assert_array_equal(x, y)


def test_realism_changes_rgb_and_depth_only_and_is_deterministic_per_seed(tmp_path):
    on, again, clean = tmp_path / "on", tmp_path / "again", tmp_path / "clean"
    generate(on, **TINY)
    generate(again, **TINY)
    generate(clean, config=SyntheticConfig(realism=RealismConfig.off()), **TINY)

    def files(root):
        return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}

    a, b, c = files(on), files(again), files(clean)
    assert a == b
    assert a.keys() == c.keys()
    differ = {k for k in a if a[k] != c[k]}
    assert any("/rgb/" in k for k in differ) and any("cld_interp" in k for k in differ)
    assert not any("/seg/" in k for k in differ)  # the labels stay clean
    for k in a:
        if "/meta/" in k:  # the joystick and the odometry are targets and truth: unchanged
            ya, yc = layout.read_yaml(on / k), layout.read_yaml(clean / k)
            assert (
                ya["ctrl_lxy_rxy"] == yc["ctrl_lxy_rxy"]
                and ya["local_position_xyz"] == yc["local_position_xyz"]
            )
    meta = layout.read_metadata(on)
    assert meta["generator_version"] == GENERATOR_VERSION
    assert meta["realism"] == {n: True for n in RealismConfig.effects()}
    assert meta["config"]["realism"]["motion_blur"]["exposure_s"] == MotionBlur().exposure_s
    assert layout.read_metadata(clean)["realism"] == {n: False for n in RealismConfig.effects()}
    for s in meta["route_summaries"]:
        assert 0.0 <= s["depth_hole_share"] <= 0.3 and 0 <= s["occluded_frames"] <= TINY["frames"]
        assert 0.0 <= s["gnss_outage_fraction"] <= 1.0


def test_a_version_1_dataset_rebuilds_with_version_1_sensors(tmp_path):
    from seqdeepipc.closed_loop.scenario import dataset_scenarios

    root = tmp_path / "v1"
    generate(root, config=SyntheticConfig(realism=RealismConfig.version1()), **TINY)
    meta = layout.read_metadata(root)
    del meta["config"]["realism"], meta["realism"]  # what version 1 wrote
    meta["generator_version"] = 1
    layout.write_yaml(root / layout.METADATA_FILE, meta)
    (scenario,) = dataset_scenarios(root, "test")
    assert scenario.config.realism == RealismConfig.version1()


def test_one_effect_off_leaves_the_others_draws_unchanged():
    seed = np.random.SeedSequence([1, 2, 3])
    rng_m = np.full((36, 64), 6.0, np.float32)
    seg = np.full((36, 64), ROAD, np.uint8)
    xyz = np.ones((36, 64, 3), np.float32)
    full = SensorRealism(RealismConfig(), 4.0, seed)
    no_flicker = SensorRealism(
        dataclasses.replace(RealismConfig(), depth_flicker=DepthFlicker(enabled=False)), 4.0, seed
    )
    np.testing.assert_array_equal(full.depth_holes(xyz, rng_m, seg), no_flicker.depth_holes(xyz, rng_m, seg))
