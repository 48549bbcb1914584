"""Training end to end on a tiny synthetic dataset: every model × K, MLflow round trip, failure status,
resume, and refusing a checkpoint of another model."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict

from helpers.model_params import model_params
from seqdeepipc.config import CONF_DIR
from seqdeepipc.nets.registry import get_spec
from seqdeepipc.train import best_checkpoint, train
from seqdeepipc.training.build import build_trainer
from seqdeepipc.training.metrics import METRICS


def expected_metrics(model: str) -> set[str]:
    """A registered model's Table 3 metrics: those of its tasks, and the blended control if it plans."""
    tasks = set(get_spec(model).tasks) | (
        {"control_blended"} if "waypoints" in get_spec(model).tasks else set()
    )
    return {m.name for m in METRICS if m.output in tasks and m.title and not m.pooled}


def make_cfg(root: Path, out: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[f"data.root={root}", f"paths.root_dir={out.parent}", "profile=smoke", *overrides],
            return_hydra_config=True,
        )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(out)
        cfg.hydra.job.num = 0
        cfg.paths.log_dir = str(out.parent / "logs")
    HydraConfig.instance().set_config(cfg)
    return cfg


# K = 1 for every model here; all 12 model x K cells also run in tests/test_sweep.py's smoke multirun.
@pytest.mark.parametrize("model", model_params())
@pytest.mark.parametrize(
    "seq", [1, pytest.param(2, marks=pytest.mark.slow), pytest.param(3, marks=pytest.mark.slow)]
)
def test_every_model_and_k_runs(synthetic_root, tmp_path, model, seq):
    cfg = make_cfg(synthetic_root, tmp_path / "run", f"model={model}", f"seq={seq}", "logger=none",
                   "+trainer.fast_dev_run=true", "callbacks=none")  # fmt: skip
    metrics = train(cfg)
    assert "val/total" in metrics and torch.isfinite(torch.tensor(metrics["val/total"]))
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert result["model"] == model and result["seq"] == seq
    expected = {"seq_deepipc": {"seg_iou", "depth_mae", "wp_mae", "ctrl_mae", "ctrl_mae_blended"},
                "deepipc": {"seg_iou", "wp_mae", "ctrl_mae", "ctrl_mae_blended"},
                "aim_mt": {"seg_iou", "depth_mae", "wp_mae", "ctrl_mae_blended"},
                "huang": {"seg_iou", "ctrl_mae"}}.get(model) or expected_metrics(model)  # fmt: skip
    got = {k.removeprefix("test/") for k in metrics if k.startswith("test/")}
    assert expected <= got
    assert not ({"seg_iou", "depth_mae", "wp_mae", "ctrl_mae", "ctrl_mae_blended"} - expected) & got
    frames = (tmp_path / "run" / "test_frames.csv").read_text().splitlines()
    first = next(m.name for m in METRICS if m.output in get_spec(model).tasks)  # seg_iou but without a camera
    assert frames[0].startswith(f"route,stem,{first}")
    assert frames[-2].startswith("avg,") and frames[-1].startswith("stddev,")


def test_the_epoch_task_losses_are_the_windows_weighted_means_of_the_steps(synthetic_root, tmp_path):
    from hydra.utils import instantiate

    from seqdeepipc.training.build import build_module

    cfg = make_cfg(synthetic_root, tmp_path / "run", "model=seq_deepipc", "seq=1", "logger=none",
                   "callbacks=none", "trainer.max_epochs=1", "trainer.limit_train_batches=3",
                   "trainer.limit_val_batches=0")  # fmt: skip
    module = build_module(cfg, instantiate(cfg.model.net), tmp_path / "run")
    steps = []
    losses_of = module._losses

    def recording(batch):
        outputs, losses = losses_of(batch)
        steps.append(({task: float(loss.detach()) for task, loss in losses.items()}, batch["rgb"].shape[0]))
        return outputs, losses

    module._losses = recording
    trainer = build_trainer(cfg, None)
    trainer.fit(module, datamodule=instantiate(cfg.data))
    assert len(steps) == 3
    windows = sum(bs for _, bs in steps)
    for task in steps[0][0]:
        expected = sum(losses[task] * bs for losses, bs in steps) / windows
        assert float(trainer.callback_metrics[f"train/{task}"]) == pytest.approx(expected, rel=1e-6), task


def test_mlflow_round_trip(synthetic_root, tmp_path):
    from mlflow.tracking import MlflowClient

    cfg = make_cfg(synthetic_root, tmp_path / "run", "model=aim_mt", "seq=1", "seed=3")
    metrics = train(cfg)
    uri = cfg.logger.tracking_uri
    assert uri.startswith("sqlite:///") and Path(uri.removeprefix("sqlite:///")).exists()
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name("seqdeepipc")
    (run,) = client.search_runs([exp.experiment_id])
    assert run.info.status == "FINISHED"
    p = run.data.params
    assert (p["model"], p["seq"], p["seed"], p["variant"]) == ("aim_mt", "1", "3", "paper")
    assert int(p["n_params"]) == 27_967_063
    for key in ("test/seg_iou", "test/depth_mae", "test/wp_mae", "test/ctrl_mae_blended", "val/total", "lr"):
        assert key in run.data.metrics, key
    assert run.data.metrics["test/wp_mae"] == pytest.approx(metrics["test/wp_mae"])
    names = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"config.yaml", "result.json", "test_frames.csv", "figures", "checkpoints"} <= names
    assert [a.path for a in client.list_artifacts(run.info.run_id, "checkpoints")] == [
        "checkpoints/best.ckpt"
    ]
    assert len(client.list_artifacts(run.info.run_id, "figures")) == 1
    inputs = client.get_run(run.info.run_id).inputs.dataset_inputs  # the runs table's Dataset column
    contexts = {t.value for i in inputs for t in i.tags if t.key == "mlflow.data.context"}
    assert contexts == {"train", "val", "test"}
    assert {i.dataset.name for i in inputs} == {synthetic_root.name}


def test_failed_run_ends_failed(synthetic_root, tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from seqdeepipc.training.lit import NavModule

    def boom(self, batch, batch_idx):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(NavModule, "training_step", boom)
    cfg = make_cfg(synthetic_root, tmp_path / "run", "model=aim_mt", "seq=1")
    with pytest.raises(RuntimeError, match="injected failure"):
        train(cfg)
    client = MlflowClient(cfg.logger.tracking_uri)
    (run,) = client.search_runs([client.get_experiment_by_name("seqdeepipc").experiment_id])
    assert run.info.status == "FAILED"


# The resume check's runs: 3 training batches an epoch, 2 test batches.
RESUME = [
    "model=aim_mt",
    "seq=1",
    "logger=none",
    "trainer.limit_train_batches=3",
    "trainer.limit_test_batches=2",
]


@pytest.fixture(scope="module")
def first_epoch(synthetic_root, tmp_path_factory) -> Path:
    """``<family>/a``: one epoch of the resume check's run (no test stage), its checkpoints/last.ckpt the
    start of the resumed run; also the checkpoint of another model for the refusal below."""
    family = tmp_path_factory.mktemp("resumed")
    train(make_cfg(synthetic_root, family / "a", *RESUME, "trainer.max_epochs=1", "test=false"))
    return family / "a"


def test_resume_matches_uninterrupted(synthetic_root, first_epoch, tmp_path):
    full = train(make_cfg(synthetic_root, tmp_path / "full" / "a", *RESUME, "trainer.max_epochs=2"))
    # ckpt_path=last: the newest last.ckpt of another run beside it, the first epoch's
    resumed = train(
        make_cfg(synthetic_root, first_epoch.parent / "b", *RESUME, "trainer.max_epochs=2", "ckpt_path=last")
    )
    for key in ("test/wp_mae", "test/seg_iou", "test/depth_mae"):
        assert resumed[key] == pytest.approx(full[key], rel=1e-5, abs=1e-6), key


class WorseEveryEpoch(L.LightningModule):
    """A one-weight module whose validation total grows every epoch: only epoch 0 is ever the best."""

    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))

    def training_step(self, batch, batch_idx):
        return (self.w - batch[0]).pow(2).mean()

    def validation_step(self, batch, batch_idx):
        self.log("val/total", float(self.current_epoch))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_last_checkpoint_is_the_final_epoch_when_validation_stops_improving(tmp_path):
    # Lightning 2.6's save_last alone writes last.ckpt only on an improving epoch; resume needs the final one.
    cfg = make_cfg(tmp_path, tmp_path / "run", "logger=none", "trainer.max_epochs=3")
    trainer = build_trainer(cfg, None)
    loader = torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.ones(4, 1)), batch_size=2)
    trainer.fit(WorseEveryEpoch(), train_dataloaders=loader, val_dataloaders=loader)
    ckpts = tmp_path / "run" / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir()) == ["best.ckpt", "last.ckpt"]
    assert best_checkpoint(trainer) == str(ckpts / "best.ckpt")
    best, last = (
        torch.load(ckpts / n, map_location="cpu", weights_only=False) for n in ("best.ckpt", "last.ckpt")
    )
    assert (best["epoch"], best["global_step"]) == (0, 2)
    assert (last["epoch"], last["global_step"]) == (2, 6)


def test_resume_into_a_new_folder_keeps_the_earlier_best(tmp_path):
    loader = torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.ones(4, 1)), batch_size=2)
    first = build_trainer(make_cfg(tmp_path, tmp_path / "a", "logger=none", "trainer.max_epochs=1"), None)
    first.fit(WorseEveryEpoch(), train_dataloaders=loader, val_dataloaders=loader)
    resumed = build_trainer(make_cfg(tmp_path, tmp_path / "b", "logger=none", "trainer.max_epochs=3"), None)
    resumed.fit(WorseEveryEpoch(), loader, loader, ckpt_path=tmp_path / "a" / "checkpoints" / "last.ckpt")
    # epochs 1 and 2 score worse than epoch 0, so the best stays epoch 0's, now also in the new folder
    assert best_checkpoint(resumed) == str(tmp_path / "b" / "checkpoints" / "best.ckpt")
    best = torch.load(best_checkpoint(resumed), map_location="cpu", weights_only=False)
    assert best["epoch"] == 0
    last = torch.load(tmp_path / "b" / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert last["epoch"] == 2
    assert sorted(p.name for p in (tmp_path / "a" / "checkpoints").iterdir()) == ["best.ckpt", "last.ckpt"]


def test_checkpoint_of_another_model_is_refused(synthetic_root, first_epoch, tmp_path):
    ckpt = first_epoch / "checkpoints" / "last.ckpt"
    cfg = make_cfg(synthetic_root, tmp_path / "huang" / "a", "model=huang", f"ckpt_path={ckpt}", "seq=1", "logger=none",
                   "test=false")  # fmt: skip
    with pytest.raises(ValueError, match="checkpoint holds model 'aim_mt' but the config builds 'huang'"):
        train(cfg)


@pytest.mark.slow
def test_closed_loop_after_training(synthetic_root, tmp_path):
    cfg = make_cfg(synthetic_root, tmp_path / "run", "model=aim_mt", "seq=1", "logger=none", "closed_loop=true",
                   "closed_loop_overrides=['episodes=1','torch_threads=1']")  # fmt: skip
    metrics = train(cfg)
    for key in ("test/cl_score", "test/cl_completion", "test/cl_success", "test/cl_infractions_per_100m"):
        assert key in metrics, key
    assert 0.0 <= metrics["test/cl_completion"] <= 100.0
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert result["metrics"]["test/cl_score"] == metrics["test/cl_score"]
    assert (tmp_path / "run" / "export" / "manifest.json").exists()
    assert (tmp_path / "run" / "closed_loop" / "episodes.csv").exists()


def _fake_cell(sweep: Path, name: str, metrics: dict, ckpt: bool = True) -> Path:
    cell = sweep / name
    (cell / "checkpoints").mkdir(parents=True)
    (cell / "result.json").write_text(json.dumps({"metrics": metrics}))
    if ckpt:
        (cell / "checkpoints" / "best.ckpt").write_bytes(b"")
    return cell


def test_closed_loop_cells_finds_the_finished_cells_without_a_score(tmp_path):
    from seqdeepipc.study.closed_loop_cells import pending_cells

    todo = _fake_cell(tmp_path, "deepipc-K1-s0", {"test/ctrl_mae": 0.1})
    _fake_cell(tmp_path, "deepipc-K3-s0", {"test/ctrl_mae": 0.1, "test/cl_score": 40.0})
    (tmp_path / "deepipc-K3-s1").mkdir()  # still training: no result yet
    assert pending_cells(tmp_path) == [todo]
    assert len(pending_cells(tmp_path, redo=True)) == 2
    _fake_cell(tmp_path, "seq_deepipc-K1-s0", {}, ckpt=False)
    with pytest.raises(
        FileNotFoundError, match=r"seq_deepipc-K1-s0/checkpoints/best.ckpt: the cell has a result but no best"
    ):
        pending_cells(tmp_path)


@pytest.mark.slow
def test_closed_loop_cells_adds_the_scores_to_a_finished_cell(synthetic_root, tmp_path):
    from seqdeepipc import cli

    cell = tmp_path / "sweep" / "aim_mt-K1-s0"
    train(make_cfg(synthetic_root, cell, "model=aim_mt", "seq=1", "logger=none"))
    before = json.loads((cell / "result.json").read_text())["metrics"]
    assert (
        cli.run("study.closed_loop_cells", [f"sweep_dir={cell.parent}", "episodes=1", "torch_threads=1"]) == 0
    )
    after = json.loads((cell / "result.json").read_text())["metrics"]
    assert {k: v for k, v in after.items() if not k.startswith("test/cl_")} == before
    assert 0.0 <= after["test/cl_completion"] <= 100.0 and "test/cl_score" in after
    assert (cell / "closed_loop" / "closed_loop.json").is_file()
