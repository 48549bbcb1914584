"""The MLflow UI links (seqdeepipc.compare.ui_links; python -m seqdeepipc.compare.ui_links prints them) and
what the runs table shows (dataset inputs), on a SQLite store in a temporary folder. The browser check of
the same links is tests/test_ui_browser.py (slow)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from helpers import fake_data
from seqdeepipc import cli
from seqdeepipc.compare import ui_links
from seqdeepipc.compare.parent_run import log_to_parent
from seqdeepipc.data.datamodule import Go2DataModule
from seqdeepipc.training import tracking

BASE = "http://127.0.0.1:5000"


def train_cfg(tmp: Path, model: str = "seq_deepipc", parent: str | None = None):
    """The keys of the train config that make_logger reads, as the logger group resolves them."""
    return OmegaConf.create(
        {
            "model": {"name": model},
            "seq": 3,
            "seed": 0,
            "variant": {"name": "paper"},
            "logger": {
                "experiment_name": "seqdeepipc",
                "run_name": f"{model}-K3-s0-paper",
                "tracking_uri": f"sqlite:///{tmp}/mlflow/mlflow.db",
                "artifact_location": str(tmp / "mlflow" / "artifacts"),
                "parent_run_id": parent,
            },
        }
    )


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A store like a sweep and a demo leave it: a parent run (kind=sweep) with comparison/comparison.md
    logged by compare.log_to_parent, one child run, then a demo run (kind=demo, from $SEQDEEPIPC_RUN_KIND)."""
    from mlflow.tracking import MlflowClient

    tmp = tmp_path_factory.mktemp("ui_store")
    cfg = train_cfg(tmp)
    uri = tracking.store_uri(cfg.logger.tracking_uri)
    client = MlflowClient(uri)
    eid = client.create_experiment("seqdeepipc", artifact_location=(tmp / "mlflow" / "artifacts").as_uri())
    parent = client.create_run(eid, run_name="sweep-1", tags={"kind": "sweep"}).info.run_id
    child = tracking.make_logger(train_cfg(tmp, parent=parent))
    tracking.end_run(child, "FINISHED")
    table = tmp / "comparison.md"
    table.write_text("# Table 3\n")
    log_to_parent([table], uri, parent)
    time.sleep(0.01)  # a later start time than the sweep's: "newest" is by start time
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(tracking.RUN_KIND_ENV, "demo")
        demo = tracking.make_logger(train_cfg(tmp, model="aim_mt"))
        demo_id = demo.run_id
    tracking.end_run(demo, "FINISHED")
    return {"uri": uri, "eid": eid, "parent": parent, "child": child.run_id, "demo": demo_id, "tmp": tmp}


def test_urls_open_in_model_training_mode():
    assert (
        ui_links.experiment_url(BASE + "/", "7")
        == f"{BASE}/#/experiments/7/runs?workflowType=machine_learning"
    )
    assert (
        ui_links.run_url(BASE, "7", "abc", "comparison/comparison.md")
        == f"{BASE}/#/experiments/7/runs/abc/artifacts/comparison/comparison.md?workflowType=machine_learning"
    )
    assert (
        ui_links.run_url(BASE, "7", "abc") == f"{BASE}/#/experiments/7/runs/abc?workflowType=machine_learning"
    )
    # an artifact path is quoted, its folders kept
    assert "/artifacts/my%20tables/a%23b.md?" in ui_links.run_url(BASE, "7", "abc", "/my tables/a#b.md")


def test_ui_base_server_is_its_own_ui_local_store_is_make_ui(monkeypatch):
    monkeypatch.delenv(ui_links.UI_ENV, raising=False)
    assert ui_links.ui_base("http://mlflow-host:5000/") == "http://mlflow-host:5000"
    assert ui_links.ui_base("sqlite:////x/mlflow.db") == "http://127.0.0.1:5000"
    assert ui_links.ui_base("sqlite:////x/mlflow.db", port=5001) == "http://127.0.0.1:5001"
    monkeypatch.setenv(ui_links.UI_ENV, "http://localhost:8080/")
    assert ui_links.ui_base("sqlite:////x/mlflow.db") == "http://localhost:8080"
    assert ui_links.ui_base("https://tracking.lab") == "https://tracking.lab"


def test_links_runs_table_newest_sweep_on_its_table_and_demo(store):
    found = ui_links.links(store["uri"], BASE)
    eid = store["eid"]
    assert [link.label for link in found] == ["runs table", "sweep (Table 3)", "demo run"]
    assert found[0].url == f"{BASE}/#/experiments/{eid}/runs?workflowType=machine_learning"
    assert found[1].url == (
        f"{BASE}/#/experiments/{eid}/runs/{store['parent']}/artifacts/comparison/comparison.md"
        "?workflowType=machine_learning"
    )
    assert found[1].note == "sweep-1"
    assert found[2].url == f"{BASE}/#/experiments/{eid}/runs/{store['demo']}?workflowType=machine_learning"
    assert found[2].note == "aim_mt-K3-s0-paper"


def test_links_of_a_sweep_without_tables_point_at_the_run(store):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(store["uri"])
    running = client.create_run(store["eid"], run_name="sweep-2", tags={"kind": "sweep"}).info.run_id
    try:
        sweep = ui_links.links(store["uri"], BASE)[1]
        assert (
            sweep.url == f"{BASE}/#/experiments/{store['eid']}/runs/{running}?workflowType=machine_learning"
        )
        assert sweep.note == "sweep-2 (RUNNING, no comparison/comparison.md yet)"
    finally:
        client.delete_run(running)


def test_links_without_the_experiment_are_empty(store):
    assert ui_links.links(store["uri"], BASE, experiment="nope") == []
    assert ui_links.format_links([], "MLflow UI") == "MLflow UI: nothing logged yet"


def test_run_links_of_a_sweep_and_of_a_run(store, monkeypatch):
    monkeypatch.delenv(ui_links.UI_ENV, raising=False)
    eid = store["eid"]
    sweep = ui_links.run_links(store["uri"], store["parent"])
    assert [link.url for link in sweep] == [
        f"{BASE}/#/experiments/{eid}/runs?workflowType=machine_learning",
        f"{BASE}/#/experiments/{eid}/runs/{store['parent']}/artifacts/comparison/comparison.md"
        "?workflowType=machine_learning",
    ]
    child = ui_links.run_links(store["uri"], store["child"], base="http://h:1")
    assert (
        child[1].url == f"http://h:1/#/experiments/{eid}/runs/{store['child']}?workflowType=machine_learning"
    )


def test_print_run_links_prints_the_links_and_survives_a_bad_run(store, capsys, monkeypatch):
    monkeypatch.delenv(ui_links.UI_ENV, raising=False)
    ui_links.print_run_links(store["uri"], store["demo"])
    out = capsys.readouterr().out
    assert out.startswith(
        f"MLflow UI (serve it with `make ui` or `mlflow ui --backend-store-uri {store['uri']}"
    )
    assert f"  run         {BASE}/#/experiments/{store['eid']}/runs/{store['demo']}?" in out
    ui_links.print_run_links(store["uri"], "0" * 32)
    assert capsys.readouterr().out.startswith(f"MLflow UI links unavailable for run {'0' * 32}: ")
    ui_links.print_run_links(None, store["demo"])  # logger=none: nothing to link
    assert capsys.readouterr().out == ""


def test_cli_prints_the_links(store, capsys):
    assert cli.run("compare.ui_links", [f"tracking_uri={store['uri']}", "port=5002"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "MLflow UI (http://127.0.0.1:5002):"
    assert lines[1].split() == [
        "runs",
        "table",
        f"http://127.0.0.1:5002/#/experiments/{store['eid']}/runs?workflowType=machine_learning",
        "(experiment",
        "'seqdeepipc')",
    ]
    assert len(lines) == 4 and "/artifacts/comparison/comparison.md?" in lines[2]


def test_run_kind_tag_comes_from_the_environment(store):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(store["uri"])
    assert client.get_run(store["demo"]).data.tags["kind"] == "demo"
    assert "kind" not in client.get_run(store["child"]).data.tags


def test_dataset_inputs_name_digest_split_and_counts(store, tmp_path):
    """A run logs every split as a dataset input: the runs table's Dataset column."""
    from mlflow.tracking import MlflowClient

    root = tmp_path / "tinyset"
    for split, name, n in [("train", "r0", 6), ("train", "r1", 4), ("val", "v0", 5), ("test", "t0", 3)]:
        fake_data.write_route(root, split, name, n)
    dm = Go2DataModule(root, seq_len=1, seq_gap=1, wp_gap=1, n_waypoints=2, bearing_gap=1)
    logger = tracking.make_logger(train_cfg(store["tmp"], model="deepipc"))
    tracking.log_dataset(logger, dm)
    tracking.end_run(logger, "FINISHED")
    inputs = MlflowClient(store["uri"]).get_run(logger.run_id).inputs.dataset_inputs
    by_split = {}
    for item in inputs:
        tags = {t.key: t.value for t in item.tags}
        by_split[tags["mlflow.data.context"]] = (item.dataset, tags)
    assert sorted(by_split) == ["test", "train", "val"]
    fingerprint = dm.fingerprint()
    train, tags = by_split["train"]
    assert train.name == "tinyset"
    assert train.digest == tracking.split_digest(fingerprint, "train", ["r0", "r1"])
    assert len(train.digest) == 12 and train.digest != by_split["val"][0].digest
    assert tags["fingerprint"] == fingerprint
    assert json.loads(train.profile) == {"routes": 2, "frames": 10}
    assert json.loads(by_split["test"][0].profile) == {"routes": 1, "frames": 3}
    assert json.loads(train.source) == {"uri": root.resolve().as_uri()}
    assert train.source_type == "local"


def test_split_digest_changes_with_the_data_not_with_k():
    a = tracking.split_digest("fp1", "train", ["r0", "r1"])
    assert a == tracking.split_digest("fp1", "train", ["r0", "r1"])
    assert a != tracking.split_digest("fp2", "train", ["r0", "r1"])
    assert a != tracking.split_digest("fp1", "train", ["r0"])
    assert a != tracking.split_digest("fp1", "val", ["r0", "r1"])


def test_dataset_inputs_skip_an_empty_split(tmp_path):
    root = tmp_path / "noval"
    fake_data.write_route(root, "train", "r0", 5)
    fake_data.write_route(root, "test", "t0", 5)
    dm = Go2DataModule(root, seq_len=1, seq_gap=1, wp_gap=1, n_waypoints=2, bearing_gap=1)
    contexts = [
        {t.key: t.value for t in i.tags}["mlflow.data.context"] for i in tracking.datamodule_inputs(dm)
    ]
    assert contexts == ["train", "test"]
    tracking.log_dataset(None, dm)  # logger=none: nothing to log, no error
