"""Bad checkpoint and weights files: every loader names the file and says what is wrong with it.

Each entry point (``seqdeepipc.load``, evaluate, export, the converter both ways, net files, the viewer,
training resume, pretrained weights) gets a real file cut to its first 100 kB, a PNG renamed ``.ckpt``,
an empty file and a missing path. Then :func:`load_checkpoint` itself on the other ways a file goes
wrong (a text file, an LFS pointer, a folder, a TorchScript artifact, a pickle of something else, a
file from a newer PyTorch, a dict without the keys the caller needs).
"""

from __future__ import annotations

import io
import pickle
import re
import types
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from PIL import Image

import seqdeepipc
from seqdeepipc import cli
from seqdeepipc import export as ex
from seqdeepipc.config import CONF_DIR
from seqdeepipc.data.view import setup
from seqdeepipc.evaluate import evaluate
from seqdeepipc.nets import build_net, load_net, save_net, to_authors_state_dict
from seqdeepipc.nets.checkpoint_io import (
    CheckpointError,
    CheckpointNotFoundError,
    describe_bytes,
    load_checkpoint,
)
from seqdeepipc.nets.convert import convert
from seqdeepipc.nets.encoders import ResNetEncoder
from seqdeepipc.train import RESUME_KEYS, train
from test_train import make_cfg

CUT = 100 * 1024
TRAINING = "a seqdeepipc training checkpoint (.ckpt"


def lightning_checkpoint(net=None) -> dict:
    """A checkpoint with the keys Lightning's ``save_checkpoint`` writes plus the ``seqdeepipc`` section
    (``net`` None: a tiny stand-in for the checks that refuse a file before the network is built)."""
    net = net or types.SimpleNamespace(name="seq_deepipc", config={}, parameters=lambda: [torch.zeros(1)],
                                       state_dict=lambda: {"w": torch.zeros(1)})  # fmt: skip
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)
    spec = dict(seq_len=1, seq_gap=3, wp_gap=5, n_waypoints=5, bearing_gap=5, input_size=[128, 256],
                control_dim=3, channel_order="rgb", rgb_dtype="uint8 0..255", frame_rate_hz=4.0)  # fmt: skip
    return {
        "epoch": 0,
        "global_step": 1,
        "pytorch-lightning_version": "2.6.0",
        "state_dict": {"net." + k: v for k, v in net.state_dict().items()},
        "loops": {"fit_loop": {}},
        "callbacks": {},
        "optimizer_states": [optimizer.state_dict()],
        "lr_schedulers": [{}],
        "seqdeepipc": {
            "version": 1,
            "net_name": net.name,
            "net_config": dict(net.config),
            "input_spec": spec,
            "config": {"variant": {"name": "paper"}},
        },
    }


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """One real Seq-DeepIPC (pretrained off, the authors' rb15 layout) as a training checkpoint, a net file
    and the authors' state dict; and the damaged copies every loader is tried on."""
    root = tmp_path_factory.mktemp("ckio")
    torch.manual_seed(0)
    net = build_net("seq_deepipc").eval()
    real = {
        "ckpt": root / "best.ckpt",
        "net": save_net(net, root / "net.pt"),
        "authors": root / "rb15.pth",
    }
    torch.save(lightning_checkpoint(net), real["ckpt"])
    torch.save(to_authors_state_dict(net, "seq_deepipc_rb15"), real["authors"])
    out = dict(real)
    for kind, path in real.items():
        cut = root / f"cut_{kind}{path.suffix}"
        with path.open("rb") as f:
            cut.write_bytes(f.read(CUT))
        out[f"cut_{kind}"] = cut
    Image.new("RGB", (8, 8), (200, 30, 30)).save(root / "photo.png")
    out["png"] = (root / "photo.png").rename(root / "photo.ckpt")
    out["empty"] = root / "empty.ckpt"
    out["empty"].write_bytes(b"")
    out["missing"] = root / "gone" / "best.ckpt"
    return out


def compose_cfg(name: str, ckpt: Path, tmp_path: Path):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(name, overrides=[f"ckpt_path={ckpt}", f"paths.root_dir={tmp_path}"])


# entry point -> (call it on a path, the kind of real file it reads, the noun its message expects)
LOADERS = {
    "seqdeepipc.load": (lambda p, tmp: seqdeepipc.load(p), "ckpt", TRAINING),
    "evaluate": (lambda p, tmp: evaluate(compose_cfg("evaluate", p, tmp)), "ckpt", TRAINING),
    "export": (
        lambda p, tmp: ex.main_from_config(compose_cfg("export", p, tmp)),
        "ckpt",
        "a training checkpoint (.ckpt) or a seqdeepipc net file",
    ),
    "export.source_from_checkpoint": (lambda p, tmp: ex.source_from_checkpoint(p), "ckpt", TRAINING),
    "view": (lambda p, tmp: setup(tmp, "test", ckpt=p), "ckpt", TRAINING),
    "train resume": (
        lambda p, tmp: train(make_cfg(tmp / "data", tmp / "run", "logger=none", f"ckpt_path={p}")),
        "ckpt",
        TRAINING,
    ),
    "load_net": (lambda p, tmp: load_net(p), "net", "a seqdeepipc-net file"),
    "convert": (
        lambda p, tmp: convert(p, tmp / "out.pt", "seq_deepipc_rb15"),
        "authors",
        "a state dict (str -> Tensor",
    ),
    "convert --to-authors": (
        lambda p, tmp: convert(p, tmp / "out.pth", "seq_deepipc_rb15", to_authors=True),
        "net",
        "a seqdeepipc-net file",
    ),
    "pretrained weights": (
        lambda p, tmp: ResNetEncoder("resnet34", in_channels=3, pretrained=str(p)),
        "authors",
        "pretrained weights (a resnet34 state dict)",
    ),
}
PROBLEMS = {
    "cut": r"truncated: 102,400 bytes of at least [\d,]+ \(the size of the tensors it lists\), and the zip "
    r"archive's central directory, written last, is missing",
    "png": "not a PyTorch file: it is a PNG image",
    "empty": r"empty file \(0 bytes\)",
    "missing": r"no such file \(no folder .*gone\)",
}


@pytest.mark.parametrize("damage", sorted(PROBLEMS))
@pytest.mark.parametrize("entry", sorted(LOADERS))
def test_every_loader_names_the_file_and_the_problem(files, tmp_path, entry, damage):
    call, kind, noun = LOADERS[entry]
    path = files[f"cut_{kind}"] if damage == "cut" else files[damage]
    with pytest.raises(ValueError) as info:
        call(path, tmp_path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert re.search(PROBLEMS[damage], message), message
    assert f"expected {noun}" in message, message
    if damage == "cut":  # torch's own error stays attached
        assert "PytorchStreamReader failed reading zip archive" in str(info.value.__cause__)
        assert "Re-copy" in message
    if damage == "missing":
        assert isinstance(info.value, FileNotFoundError)


def test_the_real_files_load(files):
    net = seqdeepipc.load(files["ckpt"])
    assert net.name == "seq_deepipc" and net.input_spec["seq_len"] == 1
    assert len(load_checkpoint(files["authors"])) == len(net.state_dict())
    # the truncation message's lower bound: the tensors the readable part lists, at most the real payload
    message = pytest.raises(CheckpointError, load_checkpoint, files["cut_ckpt"]).value.args[0]
    at_least = int(re.search(r"at least ([\d,]+)", message)[1].replace(",", ""))
    payload = sum(v.numel() * v.element_size() for v in net.state_dict().values())
    assert CUT < at_least <= payload < files["ckpt"].stat().st_size


def test_convert_cli_reports_a_cut_file(files, tmp_path, capsys):
    argv = [f"src={files['cut_authors']}", f"dst={tmp_path / 'o.pt'}", "layout=aim_mt"]
    assert cli.run("nets.convert", argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"seqdeepipc.nets.convert: error: {files['cut_authors']}: truncated: 102,400 bytes of"
    )


def test_convert_with_the_wrong_layout_names_the_file_and_the_right_layout(files, tmp_path):
    with pytest.raises(ValueError) as info:
        convert(files["authors"], tmp_path / "o.pt", "aim_mt")
    message = str(info.value)
    assert message.startswith(f"{files['authors']}: authors' layout 'aim_mt': the state dict does not fit")
    assert message.endswith(
        "its key names are those of layout=seq_deepipc_rb15 or seq_deepipc_rb15__paper_cmd4"
    )
    with pytest.raises(ValueError, match=r"best.ckpt: a seqdeepipc training checkpoint, not an authors'"):
        convert(files["ckpt"], tmp_path / "o.pt", "seq_deepipc_rb15")


def test_resume_needs_the_training_state_and_fails_before_training(tmp_path):
    weights_only = lightning_checkpoint()
    for key in ("optimizer_states", "lr_schedulers", "loops"):
        del weights_only[key]
    path = tmp_path / "weights.ckpt"
    torch.save(weights_only, path)
    cfg = make_cfg(tmp_path / "data", tmp_path / "run", "logger=none", f"ckpt_path={path}")
    with pytest.raises(
        ValueError,
        match=rf"^{re.escape(str(path))}: lacks 'optimizer_states', 'lr_schedulers', 'loops' needed to "
        r"resume training \(ckpt_path=\); it has 'epoch', 'global_step'",
    ):
        train(cfg)
    assert RESUME_KEYS == ("state_dict", "optimizer_states", "lr_schedulers", "loops")
    assert not (tmp_path / "run" / "config.yaml").exists()  # nothing was set up


def test_resume_from_last_names_the_cut_last_ckpt(files, tmp_path):
    family = tmp_path / "runs" / "seq_deepipc-K1-s0-paper"
    last = family / "20260101-000000" / "checkpoints" / "last.ckpt"
    last.parent.mkdir(parents=True)
    last.write_bytes(files["cut_ckpt"].read_bytes())
    cfg = make_cfg(tmp_path / "data", family / "20260102-000000", "logger=none", "ckpt_path=last")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(last))}: truncated: 102,400 bytes"):
        train(cfg)


def test_training_checkpoint_contents_are_checked(files, tmp_path):
    full = lightning_checkpoint()
    no_weights = {k: v for k, v in full.items() if k != "state_dict"}
    torch.save(no_weights, tmp_path / "no_weights.ckpt")
    with pytest.raises(
        ValueError, match=r"no_weights.ckpt: lacks 'state_dict' needed for the network's weights"
    ):
        seqdeepipc.load(tmp_path / "no_weights.ckpt")
    with pytest.raises(ValueError, match=r"no_weights.ckpt: lacks 'state_dict' needed to test its weights"):
        evaluate(compose_cfg("evaluate", tmp_path / "no_weights.ckpt", tmp_path))
    no_spec = dict(full, seqdeepipc={k: v for k, v in full["seqdeepipc"].items() if k != "input_spec"})
    torch.save(no_spec, tmp_path / "no_spec.ckpt")
    with pytest.raises(
        ValueError, match=r"no_spec.ckpt: the 'seqdeepipc' section lacks 'input_spec'; it has"
    ):
        evaluate(compose_cfg("evaluate", tmp_path / "no_spec.ckpt", tmp_path))
    with pytest.raises(ValueError, match=r"rb15.pth: not a seqdeepipc checkpoint \(no 'seqdeepipc' section; it is "
                       r"a bare state dict \(an authors' .pth\?\): convert it with python -m seqdeepipc.nets.convert"):  # fmt: skip
        seqdeepipc.load(files["authors"])
    with pytest.raises(
        ValueError, match=r"net.pt: not a seqdeepipc checkpoint .*it is a seqdeepipc net file"
    ):
        seqdeepipc.load(files["net"])
    assert not ex.is_training_checkpoint(files["net"]) and ex.is_training_checkpoint(files["ckpt"])


# --------------------------------------------------------------------------- load_checkpoint on its own
def write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def in_memory(save, *args, **kw) -> bytes:
    """The bytes ``save(file, *args, **kw)`` writes (np.save, np.savez, torch.save)."""
    buf = io.BytesIO()
    if save is torch.save:
        save(args[0], buf, **kw)
    else:
        save(buf, *args, **kw)
    return buf.getvalue()


def newer_format(src: Path, dst: Path) -> Path:
    """``src`` with its zip's ``version`` record set to 99, as a far newer torch would write it."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        for name in zin.namelist():
            zout.writestr(name, b"99\n" if name.endswith("/version") else zin.read(name))
    return dst


FOREIGN = {
    "text": (lambda p: write(p, b"epoch: 3\nloss: 0.2\n"), r"not a PyTorch file: it is a text file starting 'epoch: 3'"),
    "lfs": (
        lambda p: write(p, b"version https://git-lfs.github.com/spec/v1\noid sha256:00\nsize 9\n"),
        r"it is a Git LFS pointer, not the file itself \(run git lfs pull\)",
    ),
    "html": (lambda p: write(p, b"<!DOCTYPE html><title>404</title>"), r"it is an HTML page \(a failed download\?\)"),
    "npy": (lambda p: write(p, in_memory(np.save, np.zeros(3))), r"it is a NumPy \.npy array"),
    "gzip": (lambda p: write(p, b"\x1f\x8b\x08\x00" + bytes(20)), r"it is a gzip-compressed file"),
    "binary": (lambda p: write(p, bytes([0, 1, 254, 255] * 9)), r"an unknown binary format \(first bytes 00 01 fe ff"),
    "npz": (
        lambda p: write(p, in_memory(np.savez, a=np.zeros(2))),
        r"a zip archive but not one torch.save wrote \(no data.pkl; it holds a.npy\)",
    ),
    "torchscript": (
        lambda p: torch.jit.script(torch.nn.Linear(2, 2)).save(str(p)) or p,
        r"a TorchScript module \(an exported artifact: load it with seqdeepipc.runtime\)",
    ),
    "numpy inside": (
        lambda p: torch.save({"w": np.zeros(2)}, p) or p,
        r"holds Python objects a weights-only load refuses \(Unsupported global: GLOBAL numpy\.",
    ),
    "plain pickle": (lambda p: write(p, pickle.dumps({"w": 1}, protocol=2)), r"a Python pickle, not a file torch\.save wrote"),
    "tensor": (lambda p: torch.save(torch.zeros(2, 3), p) or p, r"it holds a single tensor of shape \(2, 3\), not a dict"),
    "legacy cut": (
        lambda p: write(p, in_memory(torch.save, {"w": torch.zeros(1000)}, _use_new_zipfile_serialization=False)[:-100]),
        r"truncated: the file ends after [\d,]+ bytes, before its tensor data",
    ),
}  # fmt: skip


@pytest.mark.parametrize("kind", sorted(FOREIGN))
def test_foreign_and_damaged_files_are_described(tmp_path, kind):
    make, expected = FOREIGN[kind]
    path = make(tmp_path / "model.ckpt")
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path, what="a thing to test")
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "a thing to test" in message, message
    assert re.search(expected, message), message


def test_a_legacy_format_file_still_loads(tmp_path):
    path = write(
        tmp_path / "old.pt",
        in_memory(torch.save, {"w": torch.zeros(1000)}, _use_new_zipfile_serialization=False),
    )
    assert torch.equal(load_checkpoint(path)["w"], torch.zeros(1000))


def test_newer_pytorch_format_names_both_versions(tmp_path):
    torch.save({"w": torch.zeros(3)}, tmp_path / "now.pth")
    path = newer_format(tmp_path / "now.pth", tmp_path / "future.pth")
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path, what="weights")
    assert re.fullmatch(
        rf"{re.escape(str(path))}: written by a newer PyTorch \(file format version 99; torch "
        rf"{re.escape(torch.__version__)} reads up to \d+\): load it with a newer torch; expected weights\.",
        str(info.value),
    ), str(info.value)
    assert isinstance(info.value.__cause__, RuntimeError)


def test_folders_and_missing_paths_point_at_what_is_there(tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    torch.save({"a": torch.zeros(1)}, run / "checkpoints" / "last.ckpt")
    with pytest.raises(
        CheckpointError, match=r"run: is a folder \(it holds checkpoints/last.ckpt\); expected x"
    ):
        load_checkpoint(run, what="x")
    with pytest.raises(
        CheckpointNotFoundError, match=r"best.ckpt: no such file \(beside it: last.ckpt\); expected x"
    ):
        load_checkpoint(run / "checkpoints" / "best.ckpt", what="x")


def test_required_keys_are_listed(tmp_path):
    path = tmp_path / "c.ckpt"
    torch.save({"epoch": 1, "state_dict": {}}, path)
    assert load_checkpoint(path, require=("state_dict",))["epoch"] == 1
    with pytest.raises(
        CheckpointError,
        match=r"c.ckpt: lacks 'loops', 'x' needed to go on; it has 'epoch', 'state_dict'; expected y",
    ):
        load_checkpoint(path, what="y", require=("state_dict", "loops", "x"), purpose="to go on")


def test_describe_bytes_of_a_safetensors_header():
    header = b'{"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}'
    assert describe_bytes(len(header).to_bytes(8, "little") + header).startswith("a safetensors file")
