"""Trivial baselines (what a trained model must beat) and the learning check's verdicts."""

import re

import numpy as np
import pytest
import torch

from seqdeepipc.data.layout import N_CLASSES
from seqdeepipc.learning_check import all_clear, table, verdict
from seqdeepipc.nets import list_models
from seqdeepipc.training.baselines import MeanControlPerCommand, fit_trivial, score_trivial, trivial_outputs


def fake_batch(rng: np.random.Generator, b: int = 3, k: int = 2, h: int = 4, w: int = 6) -> dict:
    depth = rng.uniform(0, 1, size=(b, k, 1, h, w)).astype(np.float32)
    depth[rng.uniform(size=depth.shape) < 0.2] = np.nan  # invalid points
    return {
        "rgb": torch.zeros(b, k, 3, h, w, dtype=torch.uint8),
        "seg": torch.from_numpy(rng.choice([1, 2, 3, 9], p=[0.5, 0.2, 0.2, 0.1], size=(b, k, h, w))),
        "depth": torch.from_numpy(depth),
        "waypoints": torch.from_numpy(rng.normal(size=(b, 5, 2)).astype(np.float32)),
        "control": torch.from_numpy(rng.uniform(-1, 1, size=(b, 3)).astype(np.float32)),
    }


def test_fit_trivial_matches_numpy_statistics():
    rng = np.random.default_rng(0)
    batches = [fake_batch(rng) for _ in range(4)]
    stats = fit_trivial(batches)
    wp = np.concatenate([b["waypoints"].numpy() for b in batches])
    ctrl = np.concatenate([b["control"].numpy() for b in batches])
    seg = np.concatenate([b["seg"][:, -1].numpy().ravel() for b in batches])  # current frame only
    depth = np.concatenate([b["depth"][:, -1].numpy().ravel() for b in batches])
    np.testing.assert_allclose(stats["waypoints"].numpy(), wp.mean(0), rtol=1e-6)
    np.testing.assert_allclose(stats["control"].numpy(), ctrl.mean(0), rtol=1e-6)
    assert int(stats["majority_class"]) == int(np.bincount(seg).argmax())
    assert float(stats["depth"]) == pytest.approx(float(np.nanmean(depth)), rel=1e-6)


def test_fit_trivial_refuses_an_empty_split():
    with pytest.raises(ValueError, match="the training split has no windows"):
        fit_trivial([])


def test_trivial_scores_equal_closed_form_values():
    rng = np.random.default_rng(1)
    train = [fake_batch(rng) for _ in range(3)]
    test = [fake_batch(rng) for _ in range(2)]
    stats = fit_trivial(train)
    out = trivial_outputs(stats, test[0])
    assert out["seg"].shape == (3, 2, N_CLASSES, 4, 6) and out["control"].shape == (3, 3)
    scores = score_trivial(stats, test)

    m = int(stats["majority_class"])
    ious, ctrl_err, wp_err, depth_err = [], [], [], []
    for b in test:
        for i in range(b["seg"].shape[0]):
            labels = b["seg"][i, -1].numpy()
            n, n_m = labels.size, int((labels == m).sum())
            # one-hot prediction of the majority class: intersection n_m, union N + (N - n_m)
            ious.append(n_m / (2 * n - n_m))
            d = b["depth"][i, -1].numpy()
            depth_err.append(np.nanmean(np.abs(d - float(stats["depth"]))))
        ctrl_err.append(np.abs(b["control"].numpy() - stats["control"].numpy()))
        wp_err.append(np.abs(b["waypoints"].numpy() - stats["waypoints"].numpy()))
    assert scores["test/seg_iou"] == pytest.approx(np.mean(ious), rel=1e-6)
    assert scores["test/ctrl_mae"] == pytest.approx(np.concatenate(ctrl_err).mean(), rel=1e-5)
    assert scores["test/wp_mae"] == pytest.approx(np.concatenate(wp_err).mean(), rel=1e-5)
    assert scores["test/depth_mae"] == pytest.approx(np.mean(depth_err), rel=1e-5)


def test_mean_control_per_command_against_numpy():
    rng = np.random.default_rng(2)
    train = [fake_batch(rng, b=4) for _ in range(3)]
    for b in train:  # straight and left only: right (2) never appears in training
        b["command"] = torch.from_numpy(rng.choice([0, 1], size=4))
    test = [fake_batch(rng, b=4) for _ in range(2)]
    for b in test:
        b["command"] = torch.tensor([0, 1, 2, 1])
    stats = fit_trivial(train)
    ctrl = np.concatenate([b["control"].numpy() for b in train])
    cmd = np.concatenate([b["command"].numpy() for b in train])
    expected = np.stack([ctrl[cmd == 0].mean(0), ctrl[cmd == 1].mean(0), ctrl.mean(0)])  # unseen: overall
    np.testing.assert_allclose(stats["control_per_command"].numpy(), expected, rtol=1e-5)
    err = [np.abs(b["control"].numpy() - expected[b["command"].numpy()]) for b in test]
    reference = MeanControlPerCommand(stats["control_per_command"])
    score_trivial(stats, test, also=[reference])
    assert reference.compute() == pytest.approx(np.concatenate(err).mean(), rel=1e-5)
    text = table([], {"test/ctrl_mae": 0.2, "test/ctrl_mae_command": 0.15})
    assert "ctrl_mae from the command alone" in text and "0.1500 (0.75× the mean control)" in text
    assert "command alone" not in table([], {"test/ctrl_mae": 0.2})


@pytest.mark.parametrize(
    ("metric", "value", "base", "expected"),
    [
        ("ctrl_mae", 0.079, 0.1, "✓"),  # 21 % lower
        ("ctrl_mae", 0.09, 0.1, "~"),
        ("ctrl_mae", 0.1, 0.1, "✗"),
        ("ctrl_mae", 0.2, 0.1, "✗"),
        ("seg_iou", 0.13, 0.1, "✓"),  # 30 % higher
        ("seg_iou", 0.11, 0.1, "~"),
        ("seg_iou", 0.09, 0.1, "✗"),
    ],
)
def test_verdict_needs_a_clear_margin(metric, value, base, expected):
    assert verdict(metric, value, base) == expected


def test_table_and_all_clear():
    baseline = {"test/wp_mae": 0.6, "test/seg_iou": 0.13}
    good = {"model": "seq_deepipc", "metrics": {"test/wp_mae": 0.3, "test/seg_iou": 0.8}, "minutes": 9.5}
    weak = {"model": "huang", "metrics": {"test/wp_mae": 0.55, "test/seg_iou": 0.8}, "minutes": 30.0}
    text = table([good, weak], baseline)
    assert "| seq_deepipc | 0.8000 (6.15×) ✓ | – | – | 0.3000 (0.50×) ✓ | – | – | 9.5 |" in text
    assert "0.5500 (0.92×) ~" in text
    assert "| trivial baseline | 0.1300 | – | – | 0.6000 | – | – | |" in text
    assert all_clear([good], baseline)
    assert not all_clear([good, weak], baseline)
    assert not all_clear([{"model": "aim_mt", "metrics": {}, "failed": True}], baseline)


def test_unknown_model_or_jobs_is_refused_before_any_training():
    from seqdeepipc.learning_check import LearningCheckConfig, main

    listed = ", ".join(list_models())
    with pytest.raises(ValueError, match=re.escape(f"models=seq_deepipc,resnet: expected some of {listed}")):
        main(LearningCheckConfig(models=["seq_deepipc", "resnet"]))
    with pytest.raises(ValueError, match="jobs=0: expected >= 1"):
        main(LearningCheckConfig(jobs=0))


def test_ratio_figure_is_written(tmp_path):
    from seqdeepipc.training.baseline_ratios import save_baseline_ratios

    baseline = {"test/wp_mae": 0.6, "test/seg_iou": 0.13}
    results = [
        {"model": "deepipc", "metrics": {"test/wp_mae": 0.3, "test/seg_iou": 0.8}},
        {"model": "x", "metrics": {}},
    ]
    path = save_baseline_ratios(
        results, baseline, ("seg_iou", "wp_mae"), {"seg_iou"}, 0.2, tmp_path / "r.png"
    )
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def pid_frames(rng: np.random.Generator, routes: list[str]) -> dict:
    n = len(routes)
    wp = np.cumsum(rng.uniform([-0.3, 0.1], [0.3, 0.6], size=(n, 5, 2)), axis=1)  # ahead, wandering
    return {
        "meta": [{"route": r} for r in routes],
        "waypoints": torch.from_numpy(wp.astype(np.float32)),
        "speed": torch.from_numpy(rng.uniform(0, 1.5, size=(n, 1)).astype(np.float32)),
        "control": torch.from_numpy(rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)),
    }


def split(batch: dict, sizes: list[int]) -> list[dict]:
    out, start = [], 0
    for size in sizes:
        out.append({k: v[start : start + size] for k, v in batch.items()})
        start += size
    return out


def run_pid(batches: list[dict], reset: bool = True) -> float:
    from seqdeepipc.training.baselines import PidOnTrueWaypoints

    pid = PidOnTrueWaypoints(turn_sign=-1.0, reset_per_route=reset)
    for b in batches:
        pid.update(b)
    return pid.compute()


def test_pid_reference_keeps_its_state_across_batches_and_resets_per_route():
    frames = pid_frames(np.random.default_rng(3), ["a"] * 4 + ["b"] * 4)
    whole = run_pid([frames])
    assert run_pid(split(frames, [3, 2, 3])) == pytest.approx(whole, rel=1e-6)
    route_a, route_b = split(frames, [4, 4])
    assert whole == pytest.approx((run_pid([route_a]) + run_pid([route_b])) / 2, rel=1e-6)
    assert run_pid([frames], reset=False) != pytest.approx(whole, rel=1e-6)  # the PID carries state
    with pytest.raises(ValueError, match="the test split has no windows"):
        run_pid([])


def test_trivial_baselines_score_both_references_in_the_test_pass(synthetic_root):
    from seqdeepipc.data.datamodule import Go2DataModule
    from seqdeepipc.training.baselines import PidOnTrueWaypoints, trivial_baselines

    dm = Go2DataModule(synthetic_root, seq_len=1, batch_size=4, num_workers=0, input_size=(16, 32))
    scores = trivial_baselines(dm, turn_sign=-1.0)
    stats = fit_trivial(dm.train_dataloader())
    pid, command = PidOnTrueWaypoints(-1.0), MeanControlPerCommand(stats["control_per_command"])
    for batch in dm.test_dataloader():
        pid.update(batch)
        command.update(batch)
    assert scores["test/ctrl_mae_blended"] == pytest.approx(pid.compute(), rel=1e-6)
    assert scores["test/ctrl_mae_command"] == pytest.approx(command.compute(), rel=1e-6)
    assert {"test/ctrl_mae", "test/wp_mae", "test/seg_iou"} <= set(scores)


def blind_batch(rng: np.random.Generator, b: int = 64) -> dict:
    """Windows whose targets are functions of what a blind policy sees: waypoints along rp1, control by command."""
    rp = rng.uniform(-5, 5, size=(b, 2, 2)).astype(np.float32)
    command = rng.integers(0, 3, size=b)
    steps = np.linspace(0.2, 1.0, 5, dtype=np.float32)[None, :, None]
    control = np.array([[0.0, 0.5, 0.0], [-0.5, 0.5, -0.3], [0.5, 0.5, 0.3]], dtype=np.float32)[command]
    return {
        "route_points": torch.from_numpy(rp),
        "speed": torch.from_numpy(rng.uniform(0, 1.5, size=(b, 1)).astype(np.float32)),
        "command": torch.from_numpy(command),
        "waypoints": torch.from_numpy(rp[:, :1] * steps),
        "control": torch.from_numpy(control),
    }


def test_blind_trees_learn_what_the_route_inputs_decide_and_score_with_the_metric_set():
    from seqdeepipc.training.baselines import BlindTrees, blind_features
    from seqdeepipc.training.metrics import MetricSet

    rng = np.random.default_rng(3)
    trees = BlindTrees(seed=0)
    for _ in range(20):
        trees.observe(blind_batch(rng))
    trees.fit()
    test = [blind_batch(rng) for _ in range(3)]
    ref = MetricSet(("waypoints", "control"))
    for batch in test:
        trees.update(batch)
        out = trees.predict(batch)
        assert out["waypoints"].shape == (64, 5, 2) and out["control"].shape == (64, 3)
        ref.update(out, batch)
    got = trees.compute()
    assert got == {f"test/{k}": pytest.approx(float(v), rel=1e-9) for k, v in ref.compute().items()}
    mean_wp = float(np.mean([(b["waypoints"] - 0).abs().mean() for b in test]))
    assert got["test/ctrl_mae"] < 0.01  # the command decides the control exactly
    assert got["test/wp_mae"] < 0.2 * mean_wp
    assert blind_features(test[0]).shape == (64, 6)  # command, rp1, rp2, speed
    with pytest.raises(ValueError, match="no-camera trees: the training split has no windows"):
        BlindTrees().fit()


def test_table_shows_the_blind_trees_row_and_the_camera_gain_with_its_margins():
    base = {"test/wp_mae": 0.6, "test/ctrl_mae": 0.12}
    trees = {"test/wp_mae": 0.30, "test/ctrl_mae": 0.080}
    results = [
        {"model": "seq_deepipc", "metrics": {"test/wp_mae": 0.21, "test/ctrl_mae": 0.070}, "minutes": 1.0},
        {"model": "aim_mt", "metrics": {"test/wp_mae": 0.27}, "minutes": 1.0},
    ]
    text = table(results, base, trees)
    assert re.search(r"\| no-camera trees \(\[rp1, rp2, speed, command\]\) \|.*0\.3000", text)
    assert "| seq_deepipc | +30.0% ✓ | +12.5% ✓ |" in text  # 1 - 0.21/0.30, 1 - 0.070/0.080
    assert "| aim_mt | +10.0% ✗ | – |" in text  # below the 20 % waypoint margin


def test_prepare_store_creates_the_sqlite_schema_once_so_parallel_runs_only_open_it(tmp_path):
    import sqlite3

    from seqdeepipc.training.tracking import prepare_store

    db = tmp_path / "mlflow" / "mlflow.db"
    prepare_store(f"sqlite:///{db}")
    tables = {r[0] for r in sqlite3.connect(db).execute("select name from sqlite_master where type='table'")}
    assert {"experiments", "runs", "alembic_version"} <= tables
    prepare_store(f"sqlite:///{db}")  # an existing store is opened, not migrated again
    prepare_store(None)  # logger=none: nothing to prepare
    prepare_store("http://127.0.0.1:5000")  # a server creates its own store


def test_blind_trees_with_extra_features_use_them_and_keep_the_command_categorical():
    from seqdeepipc.training.baselines import BlindTrees

    rng = np.random.default_rng(4)
    hidden = {}

    def batches(n):
        out = []
        for _ in range(n):
            b = blind_batch(rng)
            h = rng.uniform(-1, 1, size=(64, 1)).astype(np.float32)  # what only the "scene" shows
            b["control"] = b["control"] + torch.from_numpy(np.repeat(h, 3, 1))
            hidden[id(b)] = h
            out.append(b)
        return out

    plain, seeing = BlindTrees(), BlindTrees(extra=lambda b: hidden[id(b)])
    train = batches(20)
    for b in train:
        plain.observe(b)
        seeing.observe(b)
    plain.fit(), seeing.fit()
    assert (
        seeing.features(train[0])[:, 0].tolist() == train[0]["command"].tolist()
    )  # command first, categorical
    for b in batches(3):
        plain.update(b)
        seeing.update(b)
    assert seeing.compute()["test/ctrl_mae"] < 0.3 * plain.compute()["test/ctrl_mae"]
