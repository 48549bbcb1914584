"""Closed-loop evaluation: the oracle walks every route, the zero policy none, infractions are caught where
they happen, the score follows its formula, runs repeat exactly, and the exported artifact walks through
the onboard runtime."""

from __future__ import annotations

import csv
import json
import math
import warnings

import numpy as np
import pytest
import torch

from seqdeepipc.closed_loop import (
    DEFAULT_PENALTIES,
    KINDS,
    EpisodeConfig,
    OraclePolicy,
    RuntimePolicy,
    ScriptedPolicy,
    ZeroPolicy,
    aggregate,
    closed_loop_steps_per_second,
    dataset_scenarios,
    episode_row,
    evaluate,
    fresh_scenarios,
    make_policy,
    run_episode,
    scenario_from_world,
)
from seqdeepipc.closed_loop.infractions import check_penalties, class_name, collision_kind, penalty_factor
from seqdeepipc.closed_loop.scenario import dataclass_from_dict, with_camera_size
from seqdeepipc.closed_loop.scoring import per_100m
from seqdeepipc.data import layout
from seqdeepipc.errors import InputError
from seqdeepipc.synthetic import GroundStrip, SyntheticConfig, World, generate
from seqdeepipc.synthetic.scene import BUILDING, CAR, SIDEWALK, PrimitiveBuilder
from seqdeepipc.synthetic.world import add_person
from seqdeepipc.synthetic.writer import _plain

pytestmark = pytest.mark.usefixtures("one_thread")  # conftest: tiny nets run faster on one thread

SIZE = (64, 32)  # rendered camera width x height; the network input is 32 x 64
CONFIG = with_camera_size(SyntheticConfig(), SIZE)
PERIOD = 1.0 / CONFIG.frame_rate_hz
TICK = PERIOD / CONFIG.substeps()
FAST = EpisodeConfig(timeout_margin_s=2.0)


@pytest.fixture(scope="module")
def mlflow_store(tmp_path_factory):
    """One SQLite MLflow store for the module (creating a store costs seconds)."""
    uri = f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"
    from mlflow.tracking import MlflowClient

    return uri, MlflowClient(uri)


@pytest.fixture(scope="module")
def tiny_routes():
    """Two short test routes of a freshly built campus (about 7 m each)."""
    return fresh_scenarios(0, "test", 2, 44, CONFIG)


def straight(world: World, length: float = 12.0, **kw):
    """A straight route east along y = 0 through ``world``."""
    return scenario_from_world(world, [[0.0, 0.0], [length / 2, 0.0], [length, 0.0]], config=CONFIG, **kw)


def forward(speed: float = 1.0):
    return ScriptedPolicy([[0.0, speed, 0.0, 0.0]])


# ------------------------------------------------------------------------------------------ baselines
def test_oracle_completes_every_test_route_without_infractions(tiny_routes):
    for scenario in tiny_routes:
        result = run_episode(scenario, OraclePolicy(PERIOD), FAST)
        row = episode_row(result, DEFAULT_PENALTIES)
        assert result.outcome == "goal" and result.infractions == []
        assert row["completion_pct"] == 100.0 and row["score"] == 100.0 and row["success"] == 1
        assert float(np.hypot(*(result.path[-1] - scenario.goal))) <= FAST.goal_radius_m
        assert row["max_route_deviation_m"] < FAST.max_route_deviation_m
        assert 0.3 < row["mean_speed_mps"] <= CONFIG.kinematics.v_forward_max_mps


def test_zero_policy_completes_none(tiny_routes):
    rows = []
    for scenario in tiny_routes:
        result = run_episode(scenario, ZeroPolicy(), FAST)
        assert result.outcome == "timeout"
        assert result.steps == math.ceil(FAST.time_limit_s(scenario.route.length) / PERIOD)
        assert result.distance_m == 0.0 and result.completion_pct == 0.0
        rows.append(episode_row(result, DEFAULT_PENALTIES))
    summary = aggregate(rows)
    assert (
        summary["success_rate_pct"] == 0.0
        and summary["score"] == 0.0
        and summary["route_completion_pct"] == 0.0
    )
    assert summary["outcome_timeout"] == 2 and summary["infractions_per_100m"] == 0.0


# ---------------------------------------------------------------------------------------- infractions
@pytest.mark.parametrize(
    ("obstacle", "kind", "name"),
    [("wall", "collision_static", "building"), ("car", "collision_vehicle", "car"),
     ("person", "collision_person", "person")],
)  # fmt: skip
def test_scripted_collision_is_detected_where_the_body_meets_the_obstacle(obstacle, kind, name):
    pb = PrimitiveBuilder()
    front = 5.0  # x of the obstacle face the robot walks into
    if obstacle == "wall":
        pb.box(front + 0.5, 0.0, 0.0, 3.0, 1.0, 6.0, 0.0, BUILDING, (0.5, 0.5, 0.5))
    elif obstacle == "car":
        pb.box(front + 1.0, 0.0, 0.0, 1.5, 2.0, 4.4, 0.0, CAR, (0.2, 0.2, 0.6))
    else:
        add_person(pb, front + 0.15, 0.0, 1.7, (1, 0, 0), (0, 0, 1))  # legs are a 0.15 m cylinder
    result = run_episode(straight(World(pb.build())), forward(), EpisodeConfig(handover="none"))
    assert result.outcome == "collision" and [i.kind for i in result.infractions] == [kind]
    hit = result.infractions[0]
    assert hit.detail == name
    # the body's front (0.35 m ahead of the centre) crossed the face during the last tick
    step = CONFIG.kinematics.v_forward_max_mps * TICK
    assert front - 0.35 <= hit.x <= front - 0.35 + step
    assert abs(hit.y) < 1e-9 and hit.time_s == pytest.approx(result.time_s)


def test_a_collision_that_does_not_end_the_walk_stops_the_body_and_counts_once():
    pb = PrimitiveBuilder()
    pb.box(5.5, 0.0, 0.0, 3.0, 1.0, 6.0, 0.0, BUILDING, (0.5, 0.5, 0.5))
    cfg = EpisodeConfig(handover="none", end_on_collision=False, timeout_margin_s=0.0)
    result = run_episode(straight(World(pb.build())), forward(), cfg)
    assert result.outcome == "timeout" and [i.kind for i in result.infractions] == ["collision_static"]
    assert result.path[:, 0].max() < 5.0 - 0.35 + CONFIG.kinematics.v_forward_max_mps * TICK
    row = episode_row(result, DEFAULT_PENALTIES)
    assert row["infraction_penalty"] == DEFAULT_PENALTIES["collision_static"]
    assert row["score"] == pytest.approx(result.completion_pct * 0.65)


def test_off_route_excursion_is_detected_at_the_set_distance():
    cfg = EpisodeConfig(handover="none", max_route_deviation_m=2.0)
    strafe_left = ScriptedPolicy([[-1.0, 0.0, 0.0, 0.0]])  # negative lx = left = north here
    result = run_episode(straight(World()), strafe_left, cfg)
    assert result.outcome == "off_route" and [i.kind for i in result.infractions] == ["off_route"]
    y = result.infractions[0].y
    assert 2.0 < y <= 2.0 + CONFIG.kinematics.v_lateral_max_mps * TICK
    assert result.deviation[-1] == pytest.approx(y) and result.deviation[:-1].max() <= 2.0
    assert result.infractions[0].detail == f"{y:.2f} m"


def test_leaving_the_walkable_area_is_detected():
    walk = GroundStrip((0.0, 0.0), (12.0, 0.0), 1.0, SIDEWALK, (0.6, 0.6, 0.6))
    scenario = straight(World(strips=[walk]))
    strafe_right = ScriptedPolicy([[1.0, 0.0, 0.0, 0.0]])
    only_sidewalk = EpisodeConfig(handover="none", walkable_ground=("sidewalk",))
    result = run_episode(scenario, strafe_right, only_sidewalk)
    assert result.outcome == "off_walkable" and result.infractions[0].detail == "on terrain"
    assert -1.0 - CONFIG.kinematics.v_lateral_max_mps * TICK <= result.infractions[0].y < -1.0
    bounded = straight(World(), bounds=(-1.0, -1.5, 13.0, 1.5))
    result = run_episode(bounded, strafe_right, EpisodeConfig(handover="none"))
    assert result.outcome == "off_walkable" and result.infractions[0].detail == "outside the campus"


# --------------------------------------------------------------------------------------------- score
def test_score_is_completion_times_the_product_of_penalties(tiny_routes):
    result = run_episode(tiny_routes[0], ZeroPolicy(), FAST, max_steps=3)
    result.progress_m = 0.4 * result.route_length_m
    from seqdeepipc.closed_loop import Infraction

    kinds = ("collision_person", "collision_static", "collision_static")
    result.infractions = [Infraction(kind, 1.0 + k, 0.0, 0.0) for k, kind in enumerate(kinds)]
    row = episode_row(result, DEFAULT_PENALTIES)
    assert row["infraction_penalty"] == pytest.approx(0.50 * 0.65 * 0.65)
    assert row["score"] == pytest.approx(40.0 * 0.50 * 0.65**2, abs=1e-3)
    assert penalty_factor({"off_route": 2}, DEFAULT_PENALTIES) == pytest.approx(0.49)
    assert per_100m(3, 50.0) == 6.0 and per_100m(0, 0.0) == 0.0 and per_100m(1, 0.0) is None
    clean = dict(collision_person=0, collision_static=0, completion_pct=100.0, score=100.0, success=1)
    rows = [dict(row, distance_m=30.0, time_s=10.0), dict(row, distance_m=20.0, time_s=40.0, **clean)]
    summary = aggregate(rows)
    assert summary["score"] == pytest.approx((row["score"] + 100.0) / 2)
    assert summary["collision_static_per_100m"] == pytest.approx(100.0 * 2 / 50.0)
    assert summary["infractions_per_100m"] == pytest.approx(100.0 * 3 / 50.0)
    assert summary["mean_speed_mps"] == pytest.approx(50.0 / 50.0) and summary["success_rate_pct"] == 50.0


def test_same_seed_gives_identical_metrics_and_another_seed_differs(tiny_routes, tmp_path):
    def walk(seed: int, name: str):
        return evaluate(tiny_routes[:1], OraclePolicy(PERIOD), tmp_path / name, episodes=2, seed=seed,
                        episode_cfg=FAST, maps=False, gif_episodes=0)  # fmt: skip

    a, b, c = walk(3, "a"), walk(3, "b"), walk(4, "c")
    assert a.rows == b.rows and a.summary == b.summary
    assert (tmp_path / "a" / "episodes.csv").read_bytes() == (tmp_path / "b" / "episodes.csv").read_bytes()
    np.testing.assert_array_equal(a.results[1].path, b.results[1].path)
    assert [r["repeat"] for r in a.rows] == [0, 1]
    assert a.rows[0]["time_s"] != a.rows[1]["time_s"]  # a repeat walks with fresh noise
    assert a.rows[0]["time_s"] != c.rows[0]["time_s"]


# ------------------------------------------------------------------------------------------ scenarios
def test_dataset_routes_are_rebuilt_exactly_and_a_changed_route_file_is_refused(tmp_path):
    root = tmp_path / "data"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        generate(root, routes=(0, 0, 1), frames=20, size=SIZE, seed=5, progress=False)
    (scenario,) = dataset_scenarios(root, "test")
    route_dir = layout.split_dir(root, "test") / scenario.name
    assert scenario.route_file == layout.routepoint_file(route_dir)
    assert list(scenario.route_latlon[0]) == layout.read_routepoints(route_dir)[0]
    assert (scenario.camera.width, scenario.camera.height) == SIZE
    assert dataset_scenarios(root, "test", render_size=(32, 16))[0].camera.width == 32
    meta_path = root / layout.METADATA_FILE
    meta = layout.read_yaml(meta_path)
    assert meta["generator"] == "seqdeepipc.synthetic"
    # a dataset written while the generator lived in data/ names that module: it still loads
    layout.write_yaml(meta_path, {**meta, "generator": "seqdeepipc.data.synthetic"})
    assert dataset_scenarios(root, "test")[0].name == scenario.name
    layout.write_yaml(meta_path, {**meta, "generator": "a recorder"})
    with pytest.raises(ValueError, match="field generator is 'a recorder'"):
        dataset_scenarios(root, "test")
    layout.write_yaml(meta_path, meta)
    lats, lons = layout.read_routepoints(route_dir)
    layout.write_routepoints(route_dir, [v + 1e-5 for v in lats], lons)
    with pytest.raises(ValueError, match="route points differ"):
        dataset_scenarios(root, "test")
    with pytest.raises(FileNotFoundError, match="dataset.yml"):
        dataset_scenarios(tmp_path / "nowhere", "test")


def test_synthetic_config_round_trips_through_its_yaml_form():
    cfg = SyntheticConfig()
    assert dataclass_from_dict(SyntheticConfig, _plain(cfg), "dataset.yml: config") == cfg
    with pytest.raises(ValueError, match=r"dataset.yml: config.camera: unknown field\(s\) \['fov'\]"):
        dataclass_from_dict(SyntheticConfig, {"camera": {"fov": 90}}, "dataset.yml: config")


def test_bad_settings_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match="episode.handover must be one of"):
        EpisodeConfig(handover="teleop")
    with pytest.raises(ValueError, match="walkable_ground"):
        EpisodeConfig(walkable_ground=("lava",))
    with pytest.raises(ValueError, match=r"penalties: missing \['off_route'\]"):
        check_penalties({k: v for k, v in DEFAULT_PENALTIES.items() if k != "off_route"})
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        check_penalties({**DEFAULT_PENALTIES, "off_route": 1.5})
    with pytest.raises(ValueError, match="policy=artifact needs artifact="):
        make_policy("artifact", PERIOD)
    with pytest.raises(ValueError, match="policy must be one of"):
        make_policy("random", PERIOD)
    nan_policy = ScriptedPolicy([[0.0, float("nan"), 0.0, 0.0]])
    with pytest.raises(ValueError, match="finite joystick"):
        run_episode(straight(World()), nan_policy, FAST)
    assert set(KINDS) == set(DEFAULT_PENALTIES)


# ---------------------------------------------------------------------------------- runtime artifact
SPEC = dict(seq_len=2, seq_gap=1, wp_gap=5, n_waypoints=5, bearing_gap=2, input_size=[32, 64], control_dim=3,
            frame_rate_hz=4.0)  # fmt: skip


@pytest.fixture(scope="module")
def artifact(tmp_path_factory, mlflow_store):
    """An untrained Seq-DeepIPC (K = 2, 32 x 64) saved as a training checkpoint whose run folder has a
    result.json and whose bundle names an MLflow run, exported with the export module."""
    from seqdeepipc.export import export, source_from_checkpoint
    from seqdeepipc.nets import build_net

    base = tmp_path_factory.mktemp("closed_loop_artifact")
    uri, client = mlflow_store
    experiment = client.create_experiment("seqdeepipc", artifact_location=(base / "artifacts").as_uri())
    run_id = client.create_run(experiment, run_name="seq_deepipc-K2").info.run_id
    torch.manual_seed(0)
    net = build_net("seq_deepipc", bev_rows=32, bev_cols=64)
    run_dir = base / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "result.json").write_text(json.dumps({"model": "seq_deepipc", "seq": 2, "seed": 0}))
    bundle = {
        "version": 1,
        "net_name": net.name,
        "net_config": dict(net.config),
        "tasks": list(net.tasks),
        "protocol": {"blend_policy": "paper", "turn_sign": -1.0, "pid_reset_per_route": True},
        "input_spec": SPEC,
        "config": {"variant": {"name": "paper"}, "data": {}},
        "mlflow_run_id": run_id,
    }
    ckpt = run_dir / "checkpoints" / "best.ckpt"
    torch.save(
        {"state_dict": {f"net.{k}": v for k, v in net.state_dict().items()}, "seqdeepipc": bundle}, ckpt
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        export(source_from_checkpoint(ckpt), base / "export", formats=("torchscript",), parity_batch_size=1,
               log_to_mlflow=False)  # fmt: skip
    return {"path": base / "export", "run_dir": run_dir, "uri": uri, "run_id": run_id}


def test_the_loop_walks_the_exported_artifact_through_the_onboard_runtime(artifact, tiny_routes, tmp_path):
    scenario = tiny_routes[0]
    scenario.write_route_file(tmp_path / "routes")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = make_policy("artifact", PERIOD, artifact["path"])
    from seqdeepipc.runtime import Navigator

    assert isinstance(policy, RuntimePolicy) and isinstance(policy.navigator, Navigator)
    assert isinstance(
        policy.navigator.module, torch.jit.ScriptModule
    )  # the exported graph, not the eager net
    seen = []
    step = policy.navigator.step

    def spy(rgb, xyz, fix, speed, stamp):
        seen.append((rgb.shape, xyz.shape, fix, speed, stamp))
        control, diag = step(rgb, xyz, fix, speed, stamp)
        seen[-1] += (control.copy(), diag["fallback"])
        return control, diag

    policy.navigator.step = spy
    result = run_episode(scenario, policy, EpisodeConfig(), max_steps=7, record=True)
    assert len(seen) == result.steps == 7 and policy.navigator.encodes == 7
    assert all(s[0] == (SIZE[1], SIZE[0], 3) and s[1] == (SIZE[1], SIZE[0], 3) for s in seen)
    assert [s[4] for s in seen] == pytest.approx([k * PERIOD for k in range(7)])
    assert all(s[3] is None for s in seen)  # speed from the fixes, as in training
    warmup = 3  # bearing_gap 2 + (K - 1) * seq_gap 1 frames before the first decision
    assert [s[6] is None for s in seen] == [False] * warmup + [True] * 4
    np.testing.assert_array_equal(result.trace["handover"], [True] * warmup + [False] * 4)
    for k in range(warmup, 7):  # the joystick is the runtime's (x, y, theta) in the (lx, ly, rx) slots
        np.testing.assert_allclose(result.trace["joystick"][k], np.clip([*seen[k][5], 0.0], -1, 1), atol=1e-7)
    assert result.frames[-1]["info"]["waypoints"].shape == (5, 2) and result.frames[-1]["info"][
        "bev"
    ].shape == (32, 64)
    again = run_episode(scenario, policy, EpisodeConfig(), max_steps=7)
    np.testing.assert_array_equal(again.trace["joystick"], result.trace["joystick"])  # reset per episode


def test_cli_writes_files_into_the_run_folder_and_logs_to_the_training_run(artifact, tmp_path):
    from hydra import compose, initialize_config_dir
    from mlflow.tracking import MlflowClient

    from seqdeepipc.closed_loop.__main__ import main_from_config
    from seqdeepipc.config import CONF_DIR

    out = tmp_path / "out"
    overrides = [
        f"paths.root_dir={tmp_path}",
        f"artifact={artifact['path']}",
        "fresh.seed=0",
        "fresh.routes=1",
        "fresh.frames=24",
        f"render_size={SIZE[1]}x{SIZE[0]}",  # H x W
        "episodes=2",
        f"out_dir={out}",
        f"logger.tracking_uri={artifact['uri']}",
        "episode.timeout_speed_mps=2.0",
        "episode.timeout_margin_s=0.5",
        "pictures.gif_episodes=1",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("closed_loop", overrides=overrides)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = main_from_config(cfg)
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [r["repeat"] for r in rows] == ["0", "1"] and rows[0]["policy"] == "seq_deepipc_K2"
    record = json.loads((out / "closed_loop.json").read_text())
    assert record["metrics"]["episodes"] == 2 and record["artifact"]["model"] == "seq_deepipc"
    assert json.loads((artifact["run_dir"] / "closed_loop.json").read_text()) == record
    assert len(list((out / "maps").glob("*.png"))) == 2
    from PIL import Image

    gif = Image.open(out / "closed_loop.gif")
    assert gif.n_frames == run.results[0].steps and gif.size[0] > 2 * 144  # camera, plan, BEV and bars
    assert (out / "routes" / "test" / "r00_sunny" / "r00_sunny_routepoint_list.yml").is_file()
    client = MlflowClient(artifact["uri"])
    assert run.mlflow_run_id == artifact["run_id"]
    logged = client.get_run(artifact["run_id"]).data.metrics
    assert logged["closed_loop/score"] == pytest.approx(record["metrics"]["score"])
    assert logged["closed_loop/episodes"] == 2.0
    names = {a.path for a in client.list_artifacts(artifact["run_id"], "closed_loop")}
    assert {
        "closed_loop/episodes.csv",
        "closed_loop/closed_loop.json",
        "closed_loop/closed_loop.gif",
    } <= names


def test_baselines_log_to_a_new_run_and_the_speed_figure_counts_steps(tmp_path, mlflow_store):
    from seqdeepipc.closed_loop import log_to_mlflow

    scenarios = fresh_scenarios(1, "val", 1, 16, CONFIG)
    quick = EpisodeConfig(timeout_margin_s=0.0)
    run = evaluate(scenarios, ZeroPolicy(), tmp_path / "zero", episode_cfg=quick, maps=False, gif_episodes=0)
    uri, client = mlflow_store
    run_id = log_to_mlflow(run, uri, "closed-loop-baselines", "closed_loop-zero", tags={"policy": "zero"},
                           artifact_location=str(tmp_path / "artifacts"))  # fmt: skip
    got = client.get_run(run_id)
    assert got.info.run_name == "closed_loop-zero" and got.data.tags["policy"] == "zero"
    assert (
        got.data.metrics["closed_loop/score"] == 0.0
        and got.data.metrics["closed_loop/success_rate_pct"] == 0.0
    )
    speed = closed_loop_steps_per_second("oracle", steps=6, size=SIZE, frames=16, scenario=scenarios[0])
    assert (
        speed["steps"] == 6 and speed["steps_per_s"] > 0 and speed["render"] and speed["size"] == list(SIZE)
    )


def test_a_walkway_bin_labelled_ignore_is_named_and_counted_as_a_static_collision():
    from seqdeepipc.data.layout import IGNORE_ID

    assert class_name(IGNORE_ID) == "unlabelled"
    assert collision_kind(IGNORE_ID) == "collision_static"
    assert class_name(11) == "person"


@pytest.mark.parametrize("given", ["32x64", "32×64", [32, 64]])
def test_render_size_is_read_as_every_size_key_h_by_w(given):
    from omegaconf import OmegaConf

    from seqdeepipc.closed_loop.__main__ import render_size

    assert render_size(OmegaConf.create({"render_size": given})) == (64, 32)  # the camera's (width, height)
    assert render_size(OmegaConf.create({"render_size": None})) is None
    with pytest.raises(InputError, match=r"render_size='64': expected a size H x W \(rows x columns\)"):
        render_size(OmegaConf.create({"render_size": "64"}))
