"""The no-camera trees as rows of a sweep: the learning check's trees on a cell's windows, and the gains."""

from __future__ import annotations

import csv
import json

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from seqdeepipc.config import compose_train
from seqdeepipc.errors import InputError
from seqdeepipc.study.trees_cells import TREES_DIR, trees_report
from seqdeepipc.training.baselines import reference_baselines

pytestmark = pytest.mark.usefixtures("one_thread")


def data_config(root, k: int):
    cfg = compose_train([f"data.root={root}", f"seq={k}", "profile=quick", "data.input_size=[32,64]",
                         "data.num_workers=0"])  # fmt: skip
    return cfg, OmegaConf.create({"data": OmegaConf.to_container(cfg.data, resolve=True)})


def fake_cell(sweep, name, model, k, seed, data, rows, shift):
    """A finished cell whose per-frame errors are the trees' plus ``shift`` (metric -> offset)."""
    folder = sweep / name
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(data))
    metrics = {f"test/{m}": sum(r[m] + d for r in rows) / len(rows) for m, d in shift.items()}
    record = {"model": model, "seq": k, "seed": seed, "variant": "paper", "metrics": metrics}
    (folder / "result.json").write_text(json.dumps(record))
    with (folder / "test_frames.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["route", "stem", *shift])
        w.writeheader()
        w.writerows(
            {"route": r["route"], "stem": r["stem"], **{m: r[m] + d for m, d in shift.items()}} for r in rows
        )


def read_rows(path):
    with path.open() as f:
        return [
            {k: (v if k in ("route", "stem") else float(v)) for k, v in r.items()} for r in csv.DictReader(f)
        ]


def test_the_trees_are_the_learning_checks_and_the_gain_is_their_difference(synthetic_root, tmp_path):
    cfg, data = data_config(synthetic_root, 1)
    sweep = tmp_path / "sweep"
    # a first cell only to have a config; its frames are replaced once the trees' rows are known
    fake_cell(
        sweep, "blind-K1-s0", "blind", 1, 0, data, [{"route": "r", "stem": "0", "wp_mae": 1.0}], {"wp_mae": 0}
    )
    trees_report(sweep, n_boot=200, progress=False)
    rows = read_rows(sweep / TREES_DIR / "trees-K1.csv")
    # the learning check's trees on the same windows: the same test metrics (an independent pass)
    expected = reference_baselines(instantiate(cfg.data))["no-camera trees"]
    for metric in ("wp_mae", "ctrl_mae"):
        assert sum(r[metric] for r in rows) / len(rows) == pytest.approx(expected[f"test/{metric}"], rel=1e-6)
    # two seeds of a camera model 0.1 m better in waypoints, 0.02 worse in control than the trees, everywhere
    for seed in (0, 1):
        fake_cell(sweep, f"seq_deepipc-K1-s{seed}", "seq_deepipc", 1, seed, data, rows,
                  {"wp_mae": -0.1, "ctrl_mae": 0.02})  # fmt: skip
    text = trees_report(sweep, n_boot=200, progress=False).read_text()
    # one test route in the tiny world: too few to resample, so the gain comes without an interval
    assert "| Seq-DeepIPC | 1 | +0.100 | -0.020 |" in text
    wp = expected["test/wp_mae"]
    assert f"| Seq-DeepIPC | 1 | {100 * 0.1 / wp:+.1f} % |" in text
    with (sweep / "trees_gain.csv").open() as f:
        gains = {(r["model"], r["metric"]): float(r["gain"]) for r in csv.DictReader(f)}
    assert gains == pytest.approx({("seq_deepipc", "wp_mae"): 0.1, ("seq_deepipc", "ctrl_mae"): -0.02})


def test_a_sweep_without_a_finished_cell_is_refused(tmp_path):
    with pytest.raises(InputError, match=f"sweep_dir={tmp_path}: no finished cell"):
        trees_report(tmp_path, progress=False)
