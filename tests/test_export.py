"""Export: artifact + manifest for every model, a fresh process that never imports the training stack,
parity refusal, a net file converted from the authors' format, ONNX (optional), MLflow logging.

The four small networks (32 x 64 input) are built, checkpointed and exported once per session by
``exported(model, root)``; ``tests/test_runtime.py`` reuses them.
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import types
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from helpers.model_params import model_params
from helpers.session_tmp import locked
from seqdeepipc import export as ex
from seqdeepipc.data.layout import CLASS_NAMES, PALETTE
from seqdeepipc.export import onnx as ex_onnx
from seqdeepipc.export import writer as ex_writer
from seqdeepipc.navigation import control
from seqdeepipc.nets import (
    build_net,
    count_parameters,
    load_authors_state_dict,
    save_net,
    to_authors_state_dict,
)
from seqdeepipc.nets.registry import get_spec, list_models
from seqdeepipc.runtime.artifact import MANIFEST_FILE, read_manifest, sha256_file
from seqdeepipc.runtime.batch import parity_batch

pytestmark = pytest.mark.usefixtures("one_thread")  # conftest: tiny nets run faster on one thread

MODELS = tuple(list_models())  # the registry: a new model is tested with no edit here
H, W = 32, 64
RATE_HZ = 4.0
# the K each fixture checkpoint trained: 1, 2, 3, 1, ...
EXPORT_K = defaultdict(lambda: 1, {"seq_deepipc": 3, "deepipc": 2})  # the K each fixture checkpoint trained
SEEDS = {m: i + 1 for i, m in enumerate(MODELS)}
HAS_ONNX = ex.onnx_missing() is None
PAPER_PROTOCOL = {
    "lr": 1e-4,
    "weight_decay": 1e-4,
    "lr_patience": 5,
    "lr_factor": 0.5,
    "min_lr": 1e-6,
    "blend_policy": "paper",
    "turn_sign": -1,
    "pid_reset_per_route": True,
}


def small_net(model: str, **options):
    """One of the four nets at the small test size (BEV = input size for the DeepIPC family)."""
    torch.manual_seed(SEEDS.get(model, 0))
    extra = {"bev_rows": H, "bev_cols": W} if get_spec(model).has_bev else {}
    return build_net(model, **extra, **options).eval()


def input_spec(seq_len: int) -> dict:
    """The input spec of a test network's source: K, the frame gaps, the input size, the control."""
    gaps = {"seq_gap": 3, "wp_gap": 5, "n_waypoints": 5, "bearing_gap": 5}
    return {"seq_len": seq_len, **gaps, "input_size": [H, W], "control_dim": 3}


def write_checkpoint(net, path: Path, seq_len: int, run_id=None, tracking_uri=None, data=None) -> Path:
    """A training checkpoint as ``NavModule.on_save_checkpoint`` + ``train.py`` write it."""
    spec = {**input_spec(seq_len), "channel_order": "rgb", "rgb_dtype": "uint8 0..255"}
    data = (
        data
        if data is not None
        else {
            "root": str(path.parent / "no-such-root"),
            "frame_rate_hz": RATE_HZ,
            "invalid_points": "nan",
            "speed_unit": "mps",
        }
    )
    bundle = {
        "version": 1,
        "net_name": net.name,
        "net_config": dict(net.config),
        "protocol": PAPER_PROTOCOL,
        "tasks": list(net.tasks),
        "input_spec": spec,
        "dataset": "abc123",
        "mlflow_run_id": run_id,
        "config": {"variant": {"name": "paper"}, "data": data, "logger": {"tracking_uri": tracking_uri}},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {"state_dict": {"net." + k: v for k, v in net.state_dict().items()}, "seqdeepipc": bundle}, path
    )
    return path


@dataclass
class Exported:
    model: str
    net: torch.nn.Module  # the eager network (eval)
    source: ex.Source
    result: ex.ExportResult

    @property
    def dir(self) -> Path:
        return self.result.out_dir

    @property
    def manifest(self) -> dict:
        return self.result.manifest

    @property
    def ckpt(self) -> Path:
        return self.source.path


_EXPORTED: dict[str, Exported] = {}
FROM_CHECKPOINT = ("seq_deepipc", "aim_mt")  # the others skip the 85 / 300 MB checkpoint round trip
DONE = "exported.json"  # the manifest export() returned, written into <root>/<model>/ once it is complete


def exported(model: str, root: Path) -> Exported:
    """Build and export ``model`` once per session (TorchScript only). Two models go through a training
    checkpoint file (:func:`export.source_from_checkpoint`); the others start from the same Source
    fields in memory.

    ``root`` is shared by the xdist workers (conftest's ``export_root``): the first worker that needs a
    model exports it under a lock; the others build the same seeded network, read the same checkpoint
    and take the artifact from the folder (its files, and the manifest as the export returned it)."""
    if model not in _EXPORTED:
        folder = root / model
        with locked(root / f".{model}.lock"):
            done = (folder / DONE).is_file()
            if model in FROM_CHECKPOINT:
                ckpt = folder / "best.ckpt"
                if not done:
                    write_checkpoint(small_net(model), ckpt, EXPORT_K[model])
                source = ex.source_from_checkpoint(ckpt)
            else:
                folder.mkdir(parents=True, exist_ok=True)
                note = folder / "in-memory.txt"
                if not done:
                    note.write_text(f"untrained {model} built by tests/test_export.py\n")
                source = ex.Source(
                    net=small_net(model),
                    path=note,
                    kind="test",
                    variant="paper",
                    input_spec=input_spec(EXPORT_K[model]),
                    frame_rate_hz=RATE_HZ,
                    data=dict(ex.DATA_DEFAULTS),
                    protocol={k: PAPER_PROTOCOL[k] for k in ex.PROTOCOL_KEYS},
                )
            if done:
                source.net.float().eval()  # as export() leaves it
                out = folder / "export"
                manifest = json.loads((folder / DONE).read_text())  # as export() returned it
                files = {
                    "torchscript": out / manifest["files"]["torchscript"]["file"],
                    "manifest": out / MANIFEST_FILE,
                }
                result = ex.ExportResult(out_dir=out, files=files, manifest=manifest)
            else:
                result = ex.export(
                    source,
                    folder / "export",
                    formats=("torchscript",),
                    parity_batch_size=1,
                    log_to_mlflow=False,
                )
                (folder / DONE).write_text(json.dumps(result.manifest))
        _EXPORTED[model] = Exported(model, source.net, source, result)
    return _EXPORTED[model]


@pytest.fixture(scope="module", params=model_params())
def art(request, export_root) -> Exported:
    return exported(request.param, export_root)


def random_batch(k: int, b: int = 1, seed: int = 7) -> dict[str, torch.Tensor]:
    manifest = {
        "seq_len": k,
        "input": {
            "size": [H, W],
            "depth": {"depth_range_m": 40.0},
            "points": {"invalid_points": "nan"},
            "speed": {"dim": 1},
        },
    }
    return parity_batch(manifest, b, seed)


# ------------------------------------------------------------------------------------- the artifact
def test_artifact_files_and_manifest(art):
    net, m = art.net, art.manifest
    ts = art.dir / f"{art.model}_K{EXPORT_K[art.model]}.ts"
    assert sorted(p.name for p in art.dir.iterdir()) == sorted([ts.name, MANIFEST_FILE])
    assert read_manifest(art.dir) == json.loads((art.dir / MANIFEST_FILE).read_text()) == m
    assert m["model"] == art.model and m["variant"] == "paper" and m["seq_len"] == EXPORT_K[art.model]
    assert m["tasks"] == list(net.tasks) and m["input_keys"] == list(net.input_keys)
    assert m["timing"]["seq_gap_s"] == 3 / RATE_HZ and m["timing"]["bearing_gap_s"] == 5 / RATE_HZ
    assert m["timing"]["warmup_frames"] == 5 + (EXPORT_K[art.model] - 1) * 3
    assert m["input"]["size"] == [H, W]
    assert m["input"]["batch"]["rgb"]["shape"] == ["B", EXPORT_K[art.model], 3, H, W]
    norm = m["input"]["normalisation"]
    if "rgb" in net.input_keys:
        assert (norm["rgb_order"], norm["rgb_scale"]) == (net.config["rgb_order"], net.config["rgb_scale"])
        imagenet = net.config["rgb_scale"] != "unit"  # Huang et al. (and huang_si) feed /255 RGB-D
        assert norm["mean"] == ([0.485, 0.456, 0.406] if imagenet else None)
    else:  # a blind net reads no image: nothing to normalise
        assert norm["rgb_order"] is None and norm["mean"] is None and norm["divide_255"] is None
    assert m["classes"]["names"] == list(CLASS_NAMES) and m["classes"]["palette"] == [
        list(c) for c in PALETTE
    ]
    if get_spec(art.model).has_bev:
        assert m["bev"] == {
            "grid": "paper",
            "rows": H,
            "cols": W,
            "forward_m": 16.0,
            "lateral_m": 16.0,
            "indexing": "floor",
            "row_0": "farthest",
        }
    else:
        assert m["bev"] is None
    c = m["control"]
    assert c["channels"] == ["x", "y", "theta"] and c["recorded_channels"] == ["lx", "ly", "rx"]
    # PID on the waypoints, the MLP head, or both blended
    controller = {frozenset({"waypoints"}): "pid_only", frozenset({"control"}): "mlp_only"}.get(
        frozenset(net.tasks) & {"waypoints", "control"}, "blend"
    )
    assert c["controller"] == controller
    named = {"seq_deepipc": "blend", "deepipc": "blend", "aim_mt": "pid_only", "huang": "mlp_only"}
    assert c["controller"] == named.get(art.model, controller)
    if c["controller"] != "mlp_only":
        assert c["pid"]["turn_gains"] == list(control.TURN_GAINS) and c["pid"]["window"] == control.PID_WINDOW
    assert c["blend"] == {"eps": control.MIN_ACT_THRT, "w_pid_lat": 0.5, "w_pid_lon": 0.5}
    assert c["turn_sign"] == -1.0 and c["pid_reset_per_route"] is True
    assert m["torch_version"] == torch.__version__
    assert m["parameters"]["trainable"] == count_parameters(net)
    assert m["source"]["sha256"] == sha256_file(art.ckpt)
    assert m["source"]["kind"] == ("training_checkpoint" if art.model in FROM_CHECKPOINT else "test")
    commit = m["source"]["git_commit"]
    assert commit is None or (len(commit) == 40 and int(commit, 16) >= 0)
    assert m["files"]["torchscript"]["sha256"] == sha256_file(ts)
    assert m["parity"]["torchscript"]["max_abs_diff"] <= 1e-5
    assert set(m["parity"]["torchscript"]["per_output"]) == set(net.tasks)
    # the .ts describes itself: the manifest minus files/parity is embedded
    extra = {MANIFEST_FILE: ""}
    torch.jit.load(str(ts), _extra_files=extra)
    embedded = json.loads(extra[MANIFEST_FILE])
    assert embedded == {k: v for k, v in m.items() if k not in ("files", "parity")}


FRESH_PROCESS = r"""
import json, sys
import torch
torch.set_num_threads(1)
spec = torch.load(sys.argv[1])
report = {}
for model, path in spec["artifacts"].items():
    net = torch.jit.load(path)
    for k, case in spec["cases"][model].items():
        with torch.no_grad(), torch.jit.optimized_execution(False):
            out = net.forward(case["batch"])
        diffs = {}
        for key, want in case["expected"].items():
            got = out[key]
            same_nan = bool(torch.equal(torch.isnan(got), torch.isnan(want)))
            finite = ~torch.isnan(want)
            diffs[key] = float((got[finite] - want[finite]).abs().max()) if same_nan else float("inf")
        report[model + "/K" + k] = {"keys": sorted(out), "diffs": diffs}
report["modules"] = sorted(m for m in sys.modules if m.split(".")[0] in
                           ("seqdeepipc", "lightning", "hydra", "mlflow", "omegaconf", "cv2", "torchvision"))
print(json.dumps(report))
"""


# the study's models in make test; the opt-in ones (their scripting is checked in-process by
# tests/test_same_input.py and tests/test_nets_split.py) in a second fresh process in make test-full
STUDY_MODELS = tuple(m for m in MODELS if get_spec(m).study)
OPT_IN_MODELS = tuple(m for m in MODELS if not get_spec(m).study)


@pytest.mark.parametrize(
    "models", [STUDY_MODELS, pytest.param(OPT_IN_MODELS, marks=pytest.mark.slow)], ids=["study", "opt_in"]
)
def test_fresh_process_matches_eager_for_every_model_and_k(models, export_root, tmp_path):
    """One subprocess that imports torch only loads every artifact and runs forward(batch) for K = 1, 2, 3."""
    spec = {"artifacts": {}, "cases": {}}
    for model in models:
        e = exported(model, export_root)
        spec["artifacts"][model] = str(e.result.files["torchscript"])
        spec["cases"][model] = {}
        full = random_batch(3, b=1, seed=SEEDS[model])
        for k in (1, 2, 3):
            batch = {key: (v[:, -k:] if v.dim() >= 4 else v) for key, v in full.items()}
            with torch.no_grad():
                expected = e.net(batch)
            spec["cases"][model][str(k)] = {"batch": batch, "expected": expected}
    torch.save(spec, tmp_path / "cases.pt")
    run = subprocess.run(
        [sys.executable, "-I", "-c", FRESH_PROCESS, str(tmp_path / "cases.pt")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report.pop("modules") == []
    assert sorted(report) == sorted(f"{m}/K{k}" for m in models for k in (1, 2, 3))
    for case, result in report.items():
        model = case.split("/")[0]
        assert result["keys"] == sorted(exported(model, export_root).net.tasks), case
        assert max(result["diffs"].values()) <= 1e-5, (case, result["diffs"])


# ---------------------------------------------------------------------------------------- refusals
def test_parity_failure_refuses_to_write(export_root, tmp_path, monkeypatch):
    e = exported("aim_mt", export_root)
    broken = copy.deepcopy(e.net)
    with torch.no_grad():
        broken.planner.waypoint_head.weight.add_(1e-3)  # a subtly different network behind the same name
    monkeypatch.setattr(ex_writer, "script_net", lambda net: torch.jit.script(broken))
    out = tmp_path / "refused"
    with pytest.raises(
        ex.ParityError, match=r"TorchScript file does not match the eager network: .*'waypoints'"
    ):
        ex.export(e.source, out, formats=("torchscript",), parity_batch_size=1, log_to_mlflow=False)
    assert list(out.iterdir()) == []  # neither the .ts, its temporary file, nor a manifest


def test_compare_outputs_flags_nan_shape_and_key_mismatches():
    a = {"x": torch.tensor([1.0, float("nan")]), "y": torch.zeros(2), "z": torch.ones(1)}
    b = {"x": torch.tensor([1.0 + 2e-6, float("nan")]), "y": torch.zeros(3), "w": torch.ones(1)}
    diffs = ex.compare_outputs(a, b)
    assert diffs["x"] == float(torch.tensor(1.0 + 2e-6) - 1.0)
    assert diffs["y"] == diffs["z"] == diffs["w"] == float("inf")
    assert ex.compare_outputs({"x": torch.tensor([float("nan")])}, {"x": torch.tensor([0.0])})["x"] == float(
        "inf"
    )


def test_export_refuses_formats_without_torchscript(export_root, tmp_path):
    e = exported("aim_mt", export_root)
    for formats in (("onnx",), ("torchscript", "tflite")):
        with pytest.raises(ValueError, match="format must list torchscript"):
            ex.export(e.source, tmp_path, formats=formats)


def test_checkpoint_without_frame_rate_names_the_fix(tmp_path):
    net = types.SimpleNamespace(name="aim_mt", config={}, tasks=("seg",), state_dict=lambda: {})
    ckpt = write_checkpoint(net, tmp_path / "c.ckpt", 1, data={"root": str(tmp_path / "gone")})
    with pytest.raises(
        ValueError, match=r"c\.ckpt: cannot tell the training frame rate.*pass frame_rate_hz="
    ):
        ex.source_from_checkpoint(ckpt)
    torch.save({"state_dict": {}}, tmp_path / "plain.ckpt")
    assert not ex.is_training_checkpoint(tmp_path / "plain.ckpt")


# ------------------------------------------------------------------------ the authors' converted file
@pytest.mark.slow
def test_export_net_file_converted_from_authors_format(tmp_path):
    """An authors' aim_mt state dict -> ``load_authors_state_dict`` -> net file -> the Hydra entry."""
    from hydra import compose, initialize_config_dir

    from seqdeepipc.config import CONF_DIR

    torch.manual_seed(5)
    authors = to_authors_state_dict(build_net("aim_mt", rgb_order="bgr", rgb_scale="imagenet_255"), "aim_mt")
    net = load_authors_state_dict("aim_mt", authors)
    net_file = save_net(net, tmp_path / "aim_mt_authors.pt")
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(
            "export",
            overrides=[
                f"ckpt_path={net_file}",
                f"out_dir={tmp_path / 'out'}",
                "format=[torchscript,onnx]",
                "net_file.input_size=[32,64]",
                "net_file.seq_len=1",
                f"paths.root_dir={tmp_path}",
            ],
        )
    assert cfg.tolerance == 1e-5 and cfg.mlflow is True and cfg.name is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = ex.main_from_config(cfg)
    m = result.manifest
    assert result.out_dir == tmp_path / "out" and (tmp_path / "out" / "aim_mt_K1.ts").is_file()
    assert m["variant"] == "authors" and m["source"]["kind"] == "net_file" and m["seq_len"] == 1
    assert m["parity"]["batch"]["command"] == [3]  # the default parity batch runs every command head
    assert (
        m["input"]["normalisation"]["rgb_order"] == "bgr"
        and m["input"]["normalisation"]["flip_to_bgr"] is True
    )
    assert (
        m["input"]["points"]["invalid_points"] == "authors"
        and m["input"]["speed"]["unit"] == "authors_kmh_x25"
    )
    assert m["control"]["blend_policy"] == "authors" and m["control"]["turn_sign"] == 1.0
    assert m["control"]["pid_reset_per_route"] is False and m["timing"]["frame_rate_hz"] == 1.0
    assert m["parity"]["torchscript"]["max_abs_diff"] <= 1e-5
    if not HAS_ONNX:
        assert m["files"]["onnx"]["status"] == "skipped"
        assert "not installed (pip install onnx onnxruntime onnxscript)" in m["files"]["onnx"]["reason"]
        assert result.skipped["onnx"] == m["files"]["onnx"]["reason"]
    elif "file" not in m["files"]["onnx"]:  # an untrained net fed 0..255 values: large activations
        assert (
            m["files"]["onnx"]["status"] == "refused" and not (tmp_path / "out" / "aim_mt_K1.onnx").exists()
        )


def test_onnx_graph_failing_parity_is_refused_and_torchscript_kept(export_root, tmp_path, monkeypatch):
    e = exported("aim_mt", export_root)

    def fake_export(net, batch, path):
        path.write_bytes(b"graph")
        return {"inputs": list(net.input_keys), "outputs": list(net.tasks), "exporter": "fake"}

    def off_by_a_bit(path, batch, description):
        with torch.no_grad():
            return {k: v + 1e-4 for k, v in e.net(dict(batch)).items()}

    monkeypatch.setattr(ex_onnx, "onnx_missing", lambda: None)
    monkeypatch.setattr(ex_onnx, "export_onnx", fake_export)
    monkeypatch.setattr(ex_onnx, "run_onnx", off_by_a_bit)
    with pytest.warns(UserWarning, match="ONNX refused: the ONNX graph"):
        result = ex.export(e.source, tmp_path / "a", parity_batch_size=1, log_to_mlflow=False)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["aim_mt_K1.ts", MANIFEST_FILE]
    entry = result.manifest["files"]["onnx"]
    assert entry["status"] == "refused" and "> tolerance 1e-05" in entry["reason"]
    assert result.manifest["parity"]["onnx"]["per_output"]["waypoints"] == pytest.approx(1e-4, rel=0.05)
    with pytest.raises(ex.ParityError, match="ONNX graph"):
        ex.export(e.source, tmp_path / "b", parity_batch_size=1, log_to_mlflow=False, require_onnx=True)
    assert list((tmp_path / "b").iterdir()) == []


def test_onnx_skips_with_a_clear_message_when_missing(monkeypatch):
    for module in ("onnx", "onnxruntime", "onnxscript"):
        monkeypatch.setitem(sys.modules, module, None)  # an import of it now raises ImportError
    assert ex.onnx_missing() == (
        "ONNX skipped: onnx, onnxruntime, onnxscript not installed (pip install onnx onnxruntime onnxscript)"
    )


@pytest.mark.skipif(not HAS_ONNX, reason="onnx / onnxruntime / onnxscript not installed")
@pytest.mark.parametrize(
    "model", [pytest.param(m, marks=[] if m == "aim_mt" else pytest.mark.slow) for m in MODELS]
)
def test_onnx_graph_matches_eager(model, export_root, tmp_path):
    e = exported(model, export_root)
    # onnxruntime's CPU kernels round differently from torch's: a few 1e-5 over a ResNet (aim_mt_si: 1.4e-5)
    result = ex.export(
        e.source, tmp_path, formats=("torchscript", "onnx"), tolerance=5e-5, log_to_mlflow=False
    )
    onnx_entry = result.manifest["files"]["onnx"]
    assert "file" in onnx_entry, onnx_entry
    assert onnx_entry["sha256"] == sha256_file(tmp_path / onnx_entry["file"])
    assert onnx_entry["inputs"] == list(e.net.input_keys)
    assert result.manifest["parity"]["onnx"]["max_abs_diff"] <= 5e-5


# ------------------------------------------------------------------------------------------- MLflow
def test_artifacts_logged_to_the_training_run(export_root, tmp_path, monkeypatch):
    """The files go to the checkpoint's run under export/, through the store the training config names."""
    calls = []

    class FakeClient:
        def __init__(self, uri):
            calls.append(("uri", uri))

        def log_artifact(self, run_id, path, artifact_path):
            calls.append((run_id, Path(path).name, artifact_path))

    monkeypatch.setitem(sys.modules, "mlflow.tracking", types.SimpleNamespace(MlflowClient=FakeClient))
    e = exported("aim_mt", export_root)
    uri = f"sqlite:///{tmp_path}/store/mlflow.db"
    source = copy.copy(e.source)
    source.mlflow_run_id, source.tracking_uri = "run123", uri
    assert ex.log_artifacts(source, list(e.result.files.values())) is True
    assert calls == [("uri", uri), ("run123", "aim_mt_K1.ts", "export"), ("run123", MANIFEST_FILE, "export")]
    assert (tmp_path / "store").is_dir()  # the SQLite store's folder is made, as tracking.store_uri does
    source.mlflow_run_id = None
    assert ex.log_artifacts(source, []) is False


@pytest.mark.slow
def test_artifacts_logged_to_a_real_mlflow_run(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    run = client.create_run(client.create_experiment("export", artifact_location=(tmp_path / "art").as_uri()))
    net = small_net("aim_mt")
    ckpt = write_checkpoint(net, tmp_path / "best.ckpt", 1, run_id=run.info.run_id, tracking_uri=uri)
    result = ex.export(ex.source_from_checkpoint(ckpt), tmp_path / "out", formats=("torchscript",))
    assert result.mlflow_logged
    logged = sorted(f.path for f in client.list_artifacts(run.info.run_id, "export"))
    assert logged == ["export/aim_mt_K1.ts", "export/manifest.json"]


@pytest.mark.slow
def test_cli_writes_the_artifact(export_root, tmp_path):
    e = exported("aim_mt", export_root)
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "seqdeepipc.export",
            f"ckpt_path={e.ckpt}",
            "format=torchscript",
            f"out_dir={tmp_path / 'cli'}",
            f"paths.root_dir={tmp_path}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "torchscript" in run.stdout and (tmp_path / "cli" / "aim_mt_K1.ts").is_file()
    assert read_manifest(tmp_path / "cli")["parity"]["torchscript"]["max_abs_diff"] <= 1e-5
