"""The drive artifact (``heads=drive``): without the decoders that feed only a training loss, every output
it keeps equal to the full artifact's (bit for bit, every registry model, K = 1 and 3, the full forward and
the streaming split), what it leaves out named in its manifest, the optimisations within the tolerance,
and the onboard runtime driving either artifact alike.

The full artifacts are ``tests/test_export.py``'s (32 x 64 input, built once per session); the drive
ones are exported here from the same sources.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from helpers.model_params import model_params
from seqdeepipc import export as ex
from seqdeepipc.export import drive as dr
from seqdeepipc.nets import count_parameters, get_spec, list_models
from seqdeepipc.runtime import Artifact, Navigator, load_artifact
from seqdeepipc.runtime.artifact import MANIFEST_FILE, read_manifest
from test_export import EXPORT_K, SEEDS, exported, random_batch, small_net
from test_runtime import PERIOD, ahead, random_frame, with_timing

pytestmark = pytest.mark.usefixtures("one_thread")  # conftest: tiny nets run faster on one thread

_DRIVE: dict = {}


def drive_export(model: str, root: Path) -> ex.ExportResult:
    """The drive artifact of ``test_export``'s source of ``model``, exported once per session."""
    if model not in _DRIVE:
        source = exported(model, root).source
        _DRIVE[model] = ex.export(
            source,
            root / model / "drive",
            formats=("torchscript",),
            parity_batch_size=1,
            log_to_mlflow=False,
            heads="drive",
        )
    return _DRIVE[model]


_LOADED: dict[Path, Artifact] = {}


def loaded(folder: Path) -> Artifact:
    """``load_artifact(folder)``, once per session for each folder (the tests only read what it loads)."""
    if folder not in _LOADED:
        _LOADED[folder] = load_artifact(folder)
    return _LOADED[folder]


def run(module, batch: dict) -> tuple[dict, dict]:
    """(forward(batch), the streaming split: encode_frame per frame then decide) of a loaded artifact."""
    k = batch["rgb"].shape[1]
    with torch.no_grad(), torch.jit.optimized_execution(False):
        full = module.forward(batch)
        frames = [
            module.encode_frame(batch["rgb"][:, i], batch["points"][:, i], batch["depth"][:, i])
            for i in range(k)
        ]
        split = module.decide(frames, batch["route_points"], batch["speed"], batch["command"])
    return full, split


def same(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Bit for bit, NaN where NaN."""
    return bool(torch.equal(torch.isnan(a), torch.isnan(b))) and bool(
        torch.equal(torch.nan_to_num(a, nan=0.0), torch.nan_to_num(b, nan=0.0))
    )


# ----------------------------------------------------------------------------------------- the table
# what each registry model leaves out (the net classes' TRAINING_ONLY_HEADS); a new model is checked
# by the tests below with no edit here
LEFT_OUT = {
    "seq_deepipc": {"depth_decoder": "depth"},
    "deepipc": {},  # no depth decoder; the seg decoder drives (the BEV)
    "aim_mt": {"seg_decoder": "seg", "depth_decoder": "depth"},
    "aim_mt_si": {"seg_decoder": "seg", "depth_decoder": "depth"},
    "huang": {"seg_decoder": "seg"},
    "huang_si": {"seg_decoder": "seg"},
    "blind": {},
}


def test_what_each_registry_model_leaves_out():
    for model in list_models():
        with torch.device("meta"):  # the modules and their names; no weights needed
            net = small_net(model)
        left_out = dr.training_only(net)
        assert set(left_out.values()) <= set(net.tasks), model
        kept = set(net.tasks) - set(left_out.values())
        assert kept >= set(net.tasks) & set(dr.DRIVING_OUTPUTS), model
        if model in LEFT_OUT:
            assert left_out == LEFT_OUT[model], model


def test_a_declaration_naming_an_output_the_net_lacks_is_refused():
    with torch.device("meta"):
        net = small_net("aim_mt")
    net.__class__ = type("Patched", (type(net),), {"TRAINING_ONLY_HEADS": {"seg_decoder": "bev"}})
    with pytest.raises(ValueError, match=r"names outputs \['bev'\]"):
        dr.drive_net(net)


@pytest.mark.parametrize("model", model_params())
def test_what_drive_keeps_drives_and_what_it_leaves_out_does_not(model, export_root):
    """Each module with weights the drive net keeps changes waypoints / control when its weights move;
    each left-out module does not (so the table leaves out exactly the training-only part)."""
    net = exported(model, export_root).net  # small_net(model), built once for the export (not changed here)
    torch.manual_seed(0)
    left_out = dr.training_only(net)
    batch = random_batch(1, b=1, seed=SEEDS[model])
    driving = [t for t in net.tasks if t in dr.DRIVING_OUTPUTS]
    with torch.no_grad():
        base = net(batch)
    for name, child in net.named_children():
        if not any(p.numel() for p in child.parameters()):
            continue  # preprocessing, the BEV projection, the de-normalisation: nothing to perturb
        moved = copy.deepcopy(net)
        with torch.no_grad():
            for p in getattr(moved, name).parameters():
                p.add_(0.5 * torch.randn_like(p) + 0.05)
            out = moved(batch)
        changed = any(not torch.equal(out[t], base[t]) for t in driving)
        assert changed == (name not in left_out), (model, name)


# ------------------------------------------------------------------------------------ the equality
@pytest.mark.parametrize("model", model_params())
def test_drive_outputs_equal_the_full_artifacts(model, export_root):
    """Same inputs, K = 1 and 3: every output of the drive artifact is torch.equal to the full one's, in
    the full forward and in the streaming split; the left-out outputs are gone."""
    full = loaded(exported(model, export_root).dir).module
    result = drive_export(model, export_root)
    drive = loaded(result.out_dir).module
    net = exported(model, export_root).net
    kept = [t for t in net.tasks if t not in dr.training_only(net).values()]
    for k in (1, 3):
        batch = random_batch(k, b=1, seed=SEEDS[model] + k)
        full_forward, full_split = run(full, batch)
        drive_forward, drive_split = run(drive, batch)
        assert sorted(drive_forward) == sorted(drive_split) == sorted(kept), (model, k)
        for key in kept:
            assert same(drive_forward[key], full_forward[key]), (model, k, key)
            assert same(drive_split[key], full_split[key]), (model, k, key)


@pytest.mark.parametrize("model", model_params())
def test_drive_manifest_says_which_heads_it_holds(model, export_root):
    full = exported(model, export_root)
    result = drive_export(model, export_root)
    m, left_out = result.manifest, dr.training_only(full.net)
    k = EXPORT_K[model]
    assert result.out_dir.joinpath(f"{model}_K{k}_drive.ts").is_file()
    assert read_manifest(result.out_dir) == json.loads((result.out_dir / MANIFEST_FILE).read_text()) == m
    kept = [t for t in full.net.tasks if t not in left_out.values()]
    left = sum(count_parameters(getattr(full.net, n), trainable_only=False) for n in left_out)
    assert m["heads"] == {
        "kind": "drive",
        "outputs": kept,
        "left_out": {"modules": list(left_out), "outputs": list(left_out.values()), "parameters": left},
        "optimize": [],
    }
    assert list(m["outputs"]) == kept and m["tasks"] == list(full.net.tasks)
    assert m["parameters"]["total"] == count_parameters(full.net, trainable_only=False) - left
    assert set(m["parity"]["torchscript"]["per_output"]) == set(kept)
    assert m["parity"]["torchscript"]["max_abs_diff"] == 0.0
    assert loaded(result.out_dir).heads == "drive" and loaded(full.dir).heads == "full"
    # the default is today's artifact: every output, nothing left out
    assert full.manifest["heads"]["kind"] == "full" and full.manifest["heads"]["left_out"]["modules"] == []
    assert full.manifest["heads"]["outputs"] == list(full.net.tasks)
    if left_out:  # the weights are not in the file
        assert m["files"]["torchscript"]["bytes"] < full.manifest["files"]["torchscript"]["bytes"]


def test_an_old_manifest_is_a_full_artifact(export_root):
    e = exported("seq_deepipc", export_root)
    manifest = {k: v for k, v in e.manifest.items() if k != "heads"}
    art = Artifact(loaded(e.dir).module, manifest, e.result.files["torchscript"])
    assert art.heads == "full" and art.outputs == list(e.net.tasks)


# ------------------------------------------------------------------------------------ optimisations
def test_freeze_is_exact_and_fold_channels_last_within_the_tolerance(export_root, tmp_path):
    source = exported("seq_deepipc", export_root).source
    full = loaded(exported("seq_deepipc", export_root).dir).module
    batch = random_batch(3, b=1, seed=11)
    want, _ = run(full, batch)
    for optimize, exact in ((["freeze"], True), (["fold", "channels_last"], False)):
        result = ex.export(
            source,
            tmp_path / "_".join(optimize),
            formats=("torchscript",),
            parity_batch_size=1,
            log_to_mlflow=False,
            heads="drive",
            optimize=optimize,
        )
        assert result.manifest["heads"]["optimize"] == optimize
        art = load_artifact(result.out_dir)
        assert Navigator(art).heads == "drive"  # the runtime takes it as it is
        forward, split = run(art.module, batch)
        for key, value in forward.items():
            if exact:
                assert same(value, want[key]) and same(split[key], want[key]), (optimize, key)
            else:
                assert (value - want[key]).abs().max() <= ex.TOLERANCE, (optimize, key)
                assert (split[key] - want[key]).abs().max() <= ex.TOLERANCE, (optimize, key)


@pytest.mark.slow
@pytest.mark.skipif(ex.onnx_missing() is not None, reason="onnx / onnxruntime / onnxscript not installed")
def test_drive_onnx_graph_has_the_kept_outputs_only(export_root, tmp_path):
    source = exported("aim_mt", export_root).source
    result = ex.export(source, tmp_path, parity_batch_size=1, log_to_mlflow=False, heads="drive")
    entry = result.manifest["files"]["onnx"]
    assert "file" in entry, entry
    assert entry["outputs"] == ["waypoints"] and result.manifest["parity"]["onnx"]["max_abs_diff"] <= 5e-5


def test_bad_heads_and_optimize_are_refused(export_root, tmp_path):
    source = exported("blind", export_root).source
    with pytest.raises(ValueError, match="heads must be one of"):
        ex.export(source, tmp_path / "a", formats=("torchscript",), log_to_mlflow=False, heads="half")
    for bad in (["fast"], ["freeze", "fold"], ["freeze", "freeze"]):
        with pytest.raises(ValueError, match="optimize must list"):
            dr.check_optimize(bad)
    cfg = OmegaConf.create({"heads": "half", "ckpt_path": str(tmp_path / "none.ckpt")})
    with pytest.raises(ValueError, match="heads='half'"):  # before the (missing) checkpoint is read
        ex.main_from_config(cfg)


# ------------------------------------------------------------------------------------------ runtime
@pytest.mark.parametrize("model", [m for m in list_models() if get_spec(m).study])
def test_the_runtime_drives_either_artifact_alike(model, export_root):
    """The Navigator over the same frames and fixes with the full and the drive artifact (K = 3): the
    same controls and the same kept outputs at every step; diagnostics name the heads."""
    full_e = exported(model, export_root)
    drive_e = drive_export(model, export_root)
    navs = {}
    for heads, folder, manifest in (
        ("full", full_e.dir, full_e.manifest),
        ("drive", drive_e.out_dir, drive_e.manifest),
    ):
        art = loaded(folder)
        art = Artifact(art.module, with_timing(manifest, 3, seq_gap=2, bearing_gap=1), art.path)
        route = (
            [ahead(20.0, lateral=-4.0)[0], ahead(60.0)[0]],
            [ahead(20.0, lateral=-4.0)[1], ahead(60.0)[1]],
        )
        navs[heads] = Navigator(art, route)
    rng = np.random.default_rng(3)
    engaged = 0
    for i in range(8):
        frame = random_frame(rng)
        (u_full, d_full), (u_drive, d_drive) = (
            nav.step(*frame, ahead(0.25 * i), None, i * PERIOD) for nav in navs.values()
        )
        assert d_full["heads"] == "full" and d_drive["heads"] == "drive"
        assert np.array_equal(u_full, u_drive) and d_full["fallback"] == d_drive["fallback"], i
        if d_full["fallback"] is None:
            engaged += 1
            assert set(d_drive["outputs"]) == set(drive_e.manifest["heads"]["outputs"])
            for key, value in d_drive["outputs"].items():
                assert same(value, d_full["outputs"][key]), (i, key)
    assert engaged >= 2


def test_the_runtime_refuses_an_artifact_without_what_its_controller_reads(export_root):
    e = exported("seq_deepipc", export_root)
    manifest = copy.deepcopy(e.manifest)
    manifest["heads"]["outputs"] = ["seg", "bev", "waypoints"]  # a blend controller also reads control
    art = Artifact(loaded(e.dir).module, manifest, e.result.files["torchscript"])
    with pytest.raises(ValueError, match=r"lack \['control'\]"):
        Navigator(art)
