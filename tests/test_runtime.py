"""The onboard runtime: a light import, preprocessing identical to the data module, GNSS heading, the
frame buffer, streaming with the feature cache = full re-encoding (every model x K), the fault
fallbacks, and replay = offline evaluation on the same frames.

The exported networks come from ``tests/test_export.py`` (built once per session). An artifact's
``.ts`` is K-agnostic, so a test sets K, the gaps and the frame rate in a copy of its manifest.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import shutil
import subprocess
import sys
from functools import partial
from pathlib import Path
from typing import Dict, List

import numpy as np
import pytest
import torch
from torch import Tensor, nn

from helpers.model_params import model_params
from seqdeepipc.navigation import geo
from seqdeepipc.runtime import Artifact, FrameBuffer, GnssHeading, Navigator, load_artifact, read_route_file
from seqdeepipc.runtime.preprocess import nearest_indices, prepare_frame
from test_export import PAPER_PROTOCOL, RATE_HZ, H, W, exported

pytestmark = pytest.mark.usefixtures("one_thread")  # conftest: tiny nets run faster on one thread

LAT0, LON0 = 34.7, 137.41
PERIOD = 1.0 / RATE_HZ
_MODULES: Dict[str, torch.jit.ScriptModule] = {}


def module_of(model: str, root: Path) -> torch.jit.ScriptModule:
    """The exported model loaded once per session, as the robot loads it."""
    if model not in _MODULES:
        _MODULES[model] = load_artifact(exported(model, root).dir).module
    return _MODULES[model]


def with_timing(manifest: dict, k: int, seq_gap: int, bearing_gap: int, wp_gap: int = 5) -> dict:
    m = copy.deepcopy(manifest)
    m["seq_len"] = k
    warmup = bearing_gap + (k - 1) * seq_gap
    m["timing"].update(
        seq_gap=seq_gap,
        seq_gap_s=seq_gap / RATE_HZ,
        bearing_gap=bearing_gap,
        bearing_gap_s=bearing_gap / RATE_HZ,
        warmup_frames=warmup,
        warmup_s=warmup / RATE_HZ,
    )
    m["navigation"]["wp_gap"] = wp_gap
    return m


def artifact_for(model: str, root: Path, k: int, seq_gap: int, bearing_gap: int, wp_gap: int = 5) -> Artifact:
    e = exported(model, root)
    return Artifact(
        module_of(model, root),
        with_timing(e.manifest, k, seq_gap, bearing_gap, wp_gap),
        e.result.files["torchscript"],
    )


def ahead(metres: float, lateral: float = 0.0, heading_deg: float = 0.0) -> tuple[float, float]:
    """(lat, lon) ``metres`` along ``heading_deg`` (and ``lateral`` to its right) from the origin."""
    lat, lon = geo.from_local(lateral, metres, LAT0, LON0, math.radians(heading_deg))
    return float(lat), float(lon)


def random_frame(rng: np.random.Generator, hw=(48, 96)) -> tuple[np.ndarray, np.ndarray]:
    """An RGB image and a ZED cloud of a ground plane with a NaN sky band and a few +inf pixels."""
    h, w = hw
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    fwd = rng.uniform(0.5, 15.0, (h, w))
    cloud = np.stack([fwd, rng.uniform(-8.0, 8.0, (h, w)), np.full((h, w), -0.45)], axis=2).astype(np.float32)
    cloud[: h // 6] = np.nan
    cloud[h // 2, :3] = np.inf
    return rgb, cloud


# -------------------------------------------------------------------------------------------- import
def test_runtime_import_is_light():
    code = "import json, sys, seqdeepipc.runtime; print(json.dumps(sorted(sys.modules)))"
    run = subprocess.run([sys.executable, "-I", "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    roots = {m.split(".")[0] for m in json.loads(run.stdout)}
    assert not roots & {
        "lightning",
        "hydra",
        "mlflow",
        "cv2",
        "omegaconf",
        "yaml",
        "matplotlib",
        "torchvision",
    }
    assert {"torch", "numpy", "seqdeepipc"} <= roots


# ---------------------------------------------------------------------------------------- preprocess
def test_nearest_indices_equal_opencv():
    import cv2

    for src in (1, 7, 32, 45, 64, 100, 720, 1280):
        for dst in (1, 16, 24, 32, 40, 64, 128, 256):
            line = np.arange(src, dtype=np.float32)[None, :]
            picked = cv2.resize(line, (dst, 1), interpolation=cv2.INTER_NEAREST)[0].astype(np.int64)
            assert np.array_equal(nearest_indices(src, dst), picked), (src, dst)


@pytest.mark.parametrize("invalid_points", ["nan", "authors"])
def test_prepare_frame_equals_the_data_module(synthetic_root, invalid_points):
    from seqdeepipc.data.route import Route, read_cloud, read_rgb
    from seqdeepipc.data.windows import WindowDataset, WindowParams

    size = (24, 40)  # a real resize of the 32 x 64 frames, in both axes
    ds = WindowDataset(
        synthetic_root,
        "test",
        WindowParams(seq_len=2),
        input_size=size,
        invalid_points=invalid_points,
        cache=False,
    )
    sample = ds[3]
    route = Route.load(synthetic_root / "test_routes" / sample["meta"]["route"])
    for k, stem in enumerate(sample["meta"]["frames"]):
        files = route.frame_files(route.stems.index(stem))
        rgb, points, depth = prepare_frame(
            read_rgb(files["rgb"]), read_cloud(files["cloud"]), size, invalid_points
        )
        assert torch.equal(rgb[0], sample["rgb"][k])
        assert torch.equal(
            torch.nan_to_num(points[0], nan=-99.0), torch.nan_to_num(sample["points"][k], nan=-99.0)
        )
        assert torch.equal(
            torch.nan_to_num(depth[0], nan=-99.0), torch.nan_to_num(sample["depth"][k], nan=-99.0)
        )
    if invalid_points == "nan":
        assert torch.isnan(points).any()  # the synthetic sky is NaN: the check above compared NaN positions


# --------------------------------------------------------------------------------------------- GNSS
def test_gnss_heading_equals_the_training_data_on_a_recorded_route(synthetic_root):
    from seqdeepipc.data.route import Route

    route = Route.load(synthetic_root / "test_routes" / "r00_sunny")
    lat, lon = route.latlon[:, 0], route.latlon[:, 1]
    gap = 5
    heading = GnssHeading(bearing_gap_s=gap / 4.0, tolerance_s=0.125, min_baseline_m=0.0)
    estimates = [heading.update(i / 4.0, (lat[i], lon[i])) for i in range(route.n_frames)]
    assert all(e.bearing is None and e.speed_mps is None for e in estimates[:gap])
    bearings = np.array([e.bearing for e in estimates[gap:]])
    speeds = np.array([e.speed_mps for e in estimates[gap:]])
    np.testing.assert_allclose(bearings, geo.bearing_series(lat, lon, gap)[gap:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(speeds, geo.speed_from_fixes(lat, lon, gap, 4.0)[gap:], rtol=1e-12, atol=0)
    assert all(e.reference_age_s == gap / 4.0 for e in estimates[gap:])


def test_gnss_holds_through_identical_fixes_short_baselines_and_dropouts():
    g = GnssHeading(bearing_gap_s=0.25, tolerance_s=0.125, min_baseline_m=0.1, stale_after_s=1.0)
    walk = [ahead(0.25 * i, heading_deg=30.0) for i in range(5)]
    for i, fix in enumerate(walk):
        e = g.update(i * 0.25, fix)
    assert e.bearing_fresh and e.bearing == float(geo.bearing(*walk[3], *walk[4]))
    assert math.degrees(e.bearing) == pytest.approx(30.0, abs=0.2)  # sphere azimuth vs ellipsoid metres
    assert e.speed_mps == pytest.approx(1.0, rel=1e-6)
    held = e.bearing
    e = g.update(1.25, walk[-1])  # identical fix: standing
    assert (e.bearing, e.bearing_fresh, e.baseline_m, e.speed_mps) == (held, False, 0.0, 0.0)
    e = g.update(1.5, ahead(1.0 + 0.03, lateral=0.02, heading_deg=30.0))  # 3.6 cm of noise < 0.1 m
    assert e.bearing == held and not e.bearing_fresh and 0.0 < e.baseline_m < 0.1
    ages = [g.update(1.5 + 0.25 * j, None) for j in range(1, 6)]  # dropout
    assert all(a.dropout and a.bearing == held for a in ages)
    assert [a.stale for a in ages] == [False, False, False, False, True]  # age 0.25 .. 1.25 s, limit 1.0 s
    assert ages[-1].lat == pytest.approx(ahead(1.03, lateral=0.02, heading_deg=30.0)[0])
    back = g.update(3.0, ahead(2.5, heading_deg=90.0))  # the reference (1.5 s old) exceeds 2 x gap: held
    assert not back.dropout and not back.stale and back.bearing == held and back.reference_age_s is None
    fresh = g.update(3.25, ahead(2.5, lateral=0.3, heading_deg=90.0))
    assert fresh.bearing_fresh and math.degrees(fresh.bearing) == pytest.approx(180.0, abs=1e-4)
    assert not g.update(3.5, (float("nan"), 137.0)).bearing_fresh  # a NaN fix is a dropout


def test_gnss_rejects_bad_settings():
    with pytest.raises(ValueError, match="tolerance_s < bearing_gap_s"):
        GnssHeading(bearing_gap_s=0.25, tolerance_s=0.25)


# ------------------------------------------------------------------------------------------- buffer
def test_frame_buffer_picks_frames_at_the_trained_spacing():
    buf = FrameBuffer(seq_len=3, spacing_s=0.75, tolerance_s=0.125)  # seq_gap 3 at 4 Hz
    for i in range(6):
        buf.push(i * 0.25, {"i": torch.tensor(i)})
        assert buf.select(i * 0.25) is None  # less than (K-1) x 0.75 s = 1.5 s of frames
    for i in range(6, 12):
        buf.push(i * 0.25, {"i": torch.tensor(i)})
        assert [int(f.features["i"]) for f in buf.select(i * 0.25)] == [i - 6, i - 3, i]
    assert len(buf) <= 8  # frames older than the window are dropped
    jitter = FrameBuffer(seq_len=2, spacing_s=0.75, tolerance_s=0.125)
    for t in (0.0, 0.26, 0.49, 0.77, 1.01):
        jitter.push(t, {"t": torch.tensor(t)})
    assert [f.stamp for f in jitter.select(1.01)] == [0.26, 1.01]  # closest to 0.26 = 1.01 - 0.75
    with pytest.raises(ValueError, match="stamps must increase"):
        jitter.push(1.01, {})


# --------------------------------------------------------------------------- streaming = re-encoding
def batch_from(raw: Dict[float, tuple], stamps: List[float], diag: dict, size) -> Dict[str, Tensor]:
    """The full-forward batch for the frames the navigator used, encoded from scratch."""
    frames = [prepare_frame(*raw[t], size) for t in stamps]
    rgb, points, depth = (torch.stack([f[j][0] for f in frames])[None] for j in range(3))
    return {
        "rgb": rgb,
        "points": points,
        "depth": depth,
        "route_points": torch.tensor([diag["route_points"]], dtype=torch.float32),
        "speed": torch.tensor([[diag["speed"]]], dtype=torch.float32),
        "command": torch.tensor([diag["command"]]),
    }


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("model", model_params())
def test_streaming_with_the_feature_cache_equals_full_reencoding(model, k, export_root):
    art = artifact_for(model, export_root, k, seq_gap=2, bearing_gap=1)
    nav = Navigator(
        art, ([ahead(20.0, lateral=-4.0)[0], ahead(60.0)[0]], [ahead(20.0, lateral=-4.0)[1], ahead(60.0)[1]])
    )
    rng = np.random.default_rng(k)
    raw: Dict[float, tuple] = {}
    warmup = 1 + 2 * (k - 1)
    steps = warmup + 1  # the first decision already reuses K - 1 frames encoded at earlier steps
    for i in range(steps):
        t = i * PERIOD
        raw[t] = random_frame(rng)
        u, diag = nav.step(*raw[t], ahead(0.25 * i), None, t)
        assert diag["encoded"] and nav.encodes == i + 1  # one new frame encoded per step
        if i < warmup:
            assert diag["fallback"] is not None
    assert diag["fallback"] is None and diag["frames_used"] == [t - j * 0.5 for j in range(k - 1, -1, -1)]
    with torch.no_grad(), torch.jit.optimized_execution(False):
        full = art.module.forward(batch_from(raw, diag["frames_used"], diag, art.input_size))
    assert sorted(full) == sorted(diag["outputs"])
    for key, value in full.items():
        assert torch.equal(
            torch.nan_to_num(value, nan=-9.0), torch.nan_to_num(diag["outputs"][key], nan=-9.0)
        ), key
    assert u.shape == (3,) and np.isfinite(u).all()


# ------------------------------------------------------------------------------------------ faults
class TinyNet(nn.Module):
    """A stand-in network with the exported interface: waypoints towards rp1, a constant forward MLP."""

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        return {"mean": rgb.float().mean(dim=[1, 2, 3]).unsqueeze(1)}

    @torch.jit.export
    def decide(self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor):
        rp1 = route_points[:, 0]
        direction = rp1 / torch.linalg.vector_norm(rp1, dim=1, keepdim=True).clamp_min(1e-6)
        steps = torch.arange(1, 6, dtype=rp1.dtype).view(1, 5, 1)
        mean = torch.stack([f["mean"] for f in frames]).mean(0)
        control = torch.cat(
            [torch.zeros_like(mean), 0.5 + 0.0 * mean, 0.1 * (command.view(-1, 1) - 1.0)], dim=1
        )
        return {"waypoints": direction.unsqueeze(1) * steps, "control": control}

    def forward(self, batch: Dict[str, Tensor]) -> Dict[str, Tensor]:
        return self.decide(
            [self.encode_frame(batch["rgb"][:, 0], batch["points"][:, 0], batch["depth"][:, 0])],
            batch["route_points"],
            batch["speed"],
            batch["command"],
        )


@pytest.fixture(scope="module")
def tiny(export_root) -> Artifact:
    manifest = with_timing(exported("seq_deepipc", export_root).manifest, k=3, seq_gap=2, bearing_gap=1)
    return Artifact(torch.jit.script(TinyNet()), manifest, Path("tiny.ts"))


ROUTE_AHEAD = ([ahead(30.0)[0], ahead(60.0)[0]], [ahead(30.0)[1], ahead(60.0)[1]])


def drive(nav: Navigator, fixes, frames=None, start: int = 0, rng=None):
    """Step the navigator over fixes (frame i at i * PERIOD); returns [(control, diagnostics)]."""
    rng = rng or np.random.default_rng(0)
    out = []
    for j, fix in enumerate(fixes):
        i = start + j
        rgb, cloud = random_frame(rng, (32, 64)) if frames is None or frames[j] is None else frames[j]
        out.append(nav.step(rgb, cloud, fix, None, i * PERIOD))
    return out


def test_warm_up_then_control(tiny):
    nav = Navigator(tiny, ROUTE_AHEAD)
    results = drive(nav, [ahead(0.25 * i) for i in range(7)])
    reasons = [d["fallback"] for _, d in results]
    assert reasons == ["no_heading", "warming_up", "warming_up", "warming_up", "warming_up", None, None]
    assert all(not u.any() for u, d in results if d["fallback"]) and results[-1][0][1] > 0.0
    assert nav.encodes == 7 and results[-1][1]["command"] == geo.CMD_STRAIGHT


def test_nan_frame_falls_back_and_its_slot_stays_empty(tiny):
    nav = Navigator(tiny, ROUTE_AHEAD)
    rng = np.random.default_rng(1)
    fixes = [ahead(0.25 * i) for i in range(14)]
    frames = [None] * 14
    nan_rgb = random_frame(rng, (32, 64))[0].astype(np.float32)
    nan_rgb[3, 4, 1] = np.nan
    frames[6] = (nan_rgb, random_frame(rng, (32, 64))[1])
    frames[12] = (random_frame(rng, (32, 64))[0], np.full((32, 64, 3), np.nan, np.float32))
    window_before = None
    results = []
    for j in range(14):
        if j == 6:
            window_before = nav.policy.pid.turn.window.clone()
        results += drive(nav, [fixes[j]], [frames[j]], start=j, rng=rng)
        if j == 6:
            assert torch.equal(nav.policy.pid.turn.window, window_before)  # no PID step on a fallback
    reasons = [d["fallback"] for _, d in results]
    # frame 6 is missing from the buffer: every decision whose K stamps (t-1 s, t-0.5 s, t) include it waits
    assert reasons[5:] == [
        None,
        "invalid_frame",
        None,
        "buffer_filling",
        None,
        "buffer_filling",
        None,
        "invalid_frame",
        None,
    ]
    assert "rgb has NaN" in results[6][1]["reasons"][0] and not results[6][1]["encoded"]
    assert "xyz_cloud has no finite point" in results[12][1]["reasons"][0]
    assert nav.encodes == 12 and not results[6][0].any()


def test_gnss_dropout_holds_then_stops_then_recovers(tiny):
    nav = Navigator(tiny, ROUTE_AHEAD)  # stale after max(1 s, 3 frames) = 1 s
    fixes = [ahead(0.25 * i) for i in range(8)] + [None] * 7 + [ahead(0.25 * i) for i in range(15, 18)]
    results = drive(nav, fixes)
    reasons = [d["fallback"] for _, d in results]
    assert reasons[5:] == [None] * 7 + ["gnss_stale"] * 3 + [None] * 3
    held = results[7][1]
    for _, d in results[8:12]:  # up to 1 s without a fix: the last fix, bearing and route points are kept
        assert d["gnss_dropout"] and d["route_points"] == held["route_points"]
        assert d["bearing_deg"] == held["bearing_deg"]
    assert results[12][1]["fix_age_s"] == pytest.approx(1.25)
    back, after = results[15][1], results[16][1]
    assert not back["bearing_fresh"] and after["bearing_fresh"]  # fresh once a fix of the trained gap exists
    assert back["route_points"][0][1] == pytest.approx(30.0 - 0.25 * 15, abs=1e-6)


def test_identical_consecutive_fixes_hold_the_heading(tiny):
    nav = Navigator(tiny, ROUTE_AHEAD)
    fixes = [ahead(0.25 * i, heading_deg=45.0) for i in range(8)] + [ahead(1.75, heading_deg=45.0)] * 4
    results = drive(nav, fixes)
    moving = results[7][1]
    for u, d in results[8:]:
        assert d["fallback"] is None and not d["bearing_fresh"] and d["baseline_m"] == 0.0
        assert d["bearing_deg"] == moving["bearing_deg"] and d["route_points"] == moving["route_points"]
        assert d["speed"] == 0.0 and np.isfinite(u).all()


def test_end_of_route_stops_and_stays_stopped(tiny):
    nav = Navigator(tiny, ([ahead(3.0)[0], ahead(6.0)[0]], [ahead(3.0)[1], ahead(6.0)[1]]))
    walk = [ahead(0.1 + 0.25 * i) for i in range(30)] + [ahead(7.35 - 0.25 * i) for i in range(1, 5)]
    results = drive(nav, walk)
    reasons = [d["fallback"] for _, d in results]
    first = reasons.index("goal_reached")
    assert first == 20  # 5.1 m walked: within 1 m of the goal at 6 m (the route point at 3 m popped at 2.1 m)
    assert set(reasons[5:first]) == {None} and set(reasons[first:]) == {"goal_reached"}  # latched
    assert not any(u.any() for u, _ in results[first:])
    nav.set_route([ahead(40.0)[0]], [ahead(40.0)[1]])
    u, d = drive(nav, [ahead(6.5)], start=34)[0]
    assert d["fallback"] is None and u[1] > 0.0


def test_missing_route_and_bad_stamps(tiny, tmp_path):
    nav = Navigator(tiny)
    results = drive(nav, [ahead(0.25 * i) for i in range(7)])
    assert {d["fallback"] for _, d in results} == {"no_route"}
    route_file = tmp_path / "route.json"
    route_file.write_text(
        json.dumps(
            {
                "route_point": {"latitude": [ROUTE_AHEAD[0][0]], "longitude": [ROUTE_AHEAD[1][0]]},
                "last_point": {"latitude": ROUTE_AHEAD[0][1], "longitude": ROUTE_AHEAD[1][1]},
            }
        )
    )
    nav.set_route(*read_route_file(route_file))
    assert drive(nav, [ahead(1.75)], start=7)[0][1]["fallback"] is None
    u, d = nav.step(*random_frame(np.random.default_rng(0), (32, 64)), ahead(2.0), None, 7 * PERIOD)
    assert d["fallback"] == "stamp_not_increasing" and not u.any() and nav.encodes == 8
    assert drive(nav, [ahead(2.0)], start=8)[0][1]["fallback"] is None


def test_read_route_file_equals_the_data_layout(synthetic_root, tmp_path):
    from seqdeepipc.data import layout

    route_dir = synthetic_root / "train_routes" / "r00_sunny"
    assert read_route_file(route_dir) == tuple(layout.read_routepoints(route_dir))
    assert read_route_file(layout.routepoint_file(route_dir)) == tuple(layout.read_routepoints(route_dir))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"route_point": {"latitude": [1.0]}}))
    with pytest.raises(ValueError, match=r"bad\.json: field 'last_point' missing or malformed"):
        read_route_file(bad)


def test_navigator_refuses_a_changed_pid(tiny):
    manifest = copy.deepcopy(tiny.manifest)
    manifest["control"]["pid"]["turn_gains"] = [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="PID constants .* differ from this runtime's"):
        Navigator(Artifact(tiny.module, manifest, tiny.path))


# ------------------------------------------------------------------------------------------- replay
REPLAY_ROUTE = ("train", "r00_sunny")  # any recorded route will do; this one walks steadily from frame 10 on
REPLAY_FRAMES = range(10, 24)  # 14 frames: a route of its own in the replay root's test split
REPLAY = dict(seq_gap=2, bearing_gap=2, wp_gap=1)


@pytest.fixture(scope="module")
def replay_root(synthetic_root, tmp_path_factory) -> Path:
    """A dataset root whose test split holds frames 10..23 of a synthetic route as a route of its own."""
    from seqdeepipc.data import layout

    src = layout.split_dir(synthetic_root, REPLAY_ROUTE[0]) / REPLAY_ROUTE[1]
    root = tmp_path_factory.mktemp("replay") / "data"
    dst = root / "test_routes" / "r00_sunny"
    stems = layout.frame_stems(src)
    for i in REPLAY_FRAMES:
        for path in layout.frame_files(src, stems[i]).values():
            target = dst / path.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, target)
    shutil.copy(layout.routepoint_file(src), layout.routepoint_file(dst))
    shutil.copy(synthetic_root / layout.METADATA_FILE, root / layout.METADATA_FILE)
    return root


def offline_evaluation(net, root: Path, k: int) -> tuple[Dict[str, float], float]:
    """The offline test loop of ``NavModule`` (frame order, PID reset per route, blended control)."""
    from torch.utils.data import DataLoader

    from seqdeepipc.data.windows import WindowDataset, WindowParams, collate
    from seqdeepipc.training.lit import NavModule
    from seqdeepipc.training.weighting import FixedWeights

    params = WindowParams(
        seq_len=k,
        seq_gap=REPLAY["seq_gap"],
        wp_gap=REPLAY["wp_gap"],
        n_waypoints=5,
        bearing_gap=REPLAY["bearing_gap"],
        frame_rate_hz=RATE_HZ,
    )
    ds = WindowDataset(root, "test", params, input_size=(H, W), cache=False)
    module = NavModule(net, weighting=partial(FixedWeights), protocol=PAPER_PROTOCOL).eval()
    module.on_test_epoch_start()
    with torch.no_grad():
        for i, batch in enumerate(DataLoader(ds, batch_size=2, collate_fn=collate)):
            module.test_step(batch, i)
    column = "ctrl_mae_blended" if "waypoints" in net.tasks else "ctrl_mae"
    per_frame = {row["stem"]: row[column] for row in module._test_rows}
    return per_frame, float(np.mean(list(per_frame.values())))


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("model", model_params())
def test_replay_gives_the_offline_control_mae(model, k, export_root, replay_root, tmp_path):
    from seqdeepipc.data.route import Route
    from seqdeepipc.runtime import replay

    route_dir = replay_root / "test_routes" / "r00_sunny"
    fixes = Route.load(route_dir).latlon
    gap = REPLAY["bearing_gap"]
    baselines = geo.distance_m(fixes[:-gap, 0], fixes[:-gap, 1], fixes[gap:, 0], fixes[gap:, 1])
    assert baselines.min() > 0.1  # the runtime's minimum baseline never differs from training here
    e = exported(model, export_root)
    art_dir = tmp_path / "artifact"
    art_dir.mkdir()
    (art_dir / e.result.files["torchscript"].name).symlink_to(e.result.files["torchscript"])
    (art_dir / "manifest.json").write_text(json.dumps(with_timing(e.manifest, k, **REPLAY)))
    offline, offline_mae = offline_evaluation(e.net, replay_root, k)
    if (model, k) == ("aim_mt", 2):  # the robot's way in: the artifact folder and the route folder
        nav = Navigator.from_artifact(art_dir, route_dir)
        route = Route.load(route_dir)
        assert np.array_equal(nav.tracker.lats, route.rp_lats) and nav.seq_len == 2
    out = tmp_path / "replay"
    if (model, k) == ("aim_mt", 2):  # through the command line's entry point, with the plot
        assert replay.main([str(art_dir), str(route_dir), f"out={out}", "max_frames=9"]) == 0
        with open(out / "trace.csv") as f:
            rows = list(csv.DictReader(f))
        assert {"stamp", "pred_x", "pred_theta", "rec_x", "command", "rp1_x", "rp2_y", "fallback"} <= set(
            rows[0]
        )
        assert (out / "trace.png").stat().st_size > 1000
        replay_mae = json.loads((out / "summary.json").read_text())["ctrl_mae"]
        channels = ["x", "y", "theta"]
    else:
        result = replay.replay(load_artifact(art_dir), route_dir, out=out, max_frames=9, plot=False)
        rows, replay_mae, channels = result.rows, result.ctrl_mae, result.control_channels
    assert len(rows) == 9
    per_frame = {
        r["stem"]: np.mean([abs(float(r[f"pred_{c}"]) - float(r[f"rec_{c}"])) for c in channels])
        for r in rows
        if not r["fallback"]
    }
    # the same frames: the runtime engages exactly at the first training window's current frame
    assert sorted(per_frame) == sorted(offline)
    for stem, value in offline.items():
        assert per_frame[stem] == pytest.approx(value, abs=1e-5), stem  # outputs agree to the parity bound
    assert replay_mae == pytest.approx(offline_mae, abs=1e-5)


def test_speed_in_the_trained_unit_matches_the_data_module():
    from seqdeepipc.runtime.navigator import speed_in_trained_unit

    lats, lons = zip(*[ahead(1.3 * i) for i in range(12)])  # 1.3 m per frame at 1 Hz
    for unit in ("mps", "authors_kmh_x25"):
        trained = geo.speed_from_fixes(lats, lons, gap=5, frame_rate_hz=1.0, unit=unit)[5:]
        mps = geo.speed_from_fixes(lats, lons, gap=5, frame_rate_hz=1.0, unit="mps")[5:]
        converted = [speed_in_trained_unit(v, unit, bearing_gap=5) for v in mps]
        np.testing.assert_allclose(converted, trained, rtol=1e-12)
    with pytest.raises(ValueError, match="speed unit 'kmh' unknown"):
        speed_in_trained_unit(1.0, "kmh", 5)


def test_load_artifact_checks_hash_version_and_format(export_root, tmp_path):
    e = exported("aim_mt", export_root)
    ts = e.result.files["torchscript"]

    def artifact_dir(name: str, **changes) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        (folder / ts.name).symlink_to(ts)
        manifest = copy.deepcopy(e.manifest)
        for key, value in changes.items():
            section, _, field = key.partition("__")
            (manifest[section] if field else manifest).update({field or section: value})
        (folder / "manifest.json").write_text(json.dumps(manifest))
        return folder

    with pytest.raises(ValueError, match=r"aim_mt_K1\.ts: sha256 differs from files\.torchscript\.sha256"):
        load_artifact(artifact_dir("hash", files={"torchscript": {"file": ts.name, "sha256": "0" * 64}}))
    with pytest.raises(ValueError, match=r"manifest\.json: field 'format' must be 'seqdeepipc-artifact'"):
        load_artifact(artifact_dir("format", format="something-else"))
    with pytest.raises(ValueError, match="this runtime reads manifest versions <= 1"):
        load_artifact(artifact_dir("version", version=2))
    with pytest.warns(UserWarning, match="exported with torch 99.0.0, newer than this torch"):
        art = load_artifact(artifact_dir("newer", torch_version="99.0.0") / ts.name, verify=False)
    with pytest.warns(UserWarning, match="newer than this torch"):
        nav = Navigator.from_artifact(art.path.parent, None)
    assert nav.tracker is None and nav.seq_len == 1 and nav.module is not None


def test_replay_command_line_usage():
    from seqdeepipc.runtime.replay import parse_args

    with pytest.raises(SystemExit, match=r"usage: python -m seqdeepipc.runtime.replay ARTIFACT ROUTE_DIR"):
        parse_args(["only-one"])
    with pytest.raises(SystemExit, match=r"unknown options: \['speed'\]"):
        parse_args(["a", "b", "speed=3"])
    args = parse_args(["a", "b", "out=o", "max_frames=9", "min_baseline_m=0.2", "plot=false"])
    assert args == {
        "artifact": "a",
        "route_dir": "b",
        "out": "o",
        "max_frames": 9,
        "min_baseline_m": 0.2,
        "plot": False,
    }
