"""training.probes: the blank-camera probe and its way through NavModule and study.test_sets."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from seqdeepipc.benchmarks.inputs import random_batch
from seqdeepipc.benchmarks.models import net_options
from seqdeepipc.config import CONF_DIR
from seqdeepipc.nets import build_net
from seqdeepipc.study.test_sets import parse_sets
from seqdeepipc.training.build import build_module
from seqdeepipc.training.lit import NavModule
from seqdeepipc.training.probes import CAMERA_KEYS, blank_camera, blank_current, check_probe, make_probe
from seqdeepipc.training.weighting import FixedWeights
from test_export import PAPER_PROTOCOL

SIZE = (32, 64)


def test_blank_camera_makes_the_rgb_its_mean_colour_and_every_point_invalid():
    batch = random_batch(3, 2, SIZE, targets=True)
    out = blank_camera(batch, invalid_points="nan")
    rgb = batch["rgb"].numpy().astype(np.float64)
    for k in range(2):
        for c in range(3):
            assert (out["rgb"][:, k, c] == round(rgb[:, k, c].mean())).all()
    assert out["rgb"].dtype == torch.uint8 and out["rgb"].shape == batch["rgb"].shape
    assert torch.isnan(out["points"]).all() and torch.isnan(out["depth"]).all()
    for key in ("route_points", "speed", "command", "seg", "waypoints", "control"):
        assert out[key] is batch[key]  # the measurements and the labels are left alone
    assert not torch.isnan(batch["depth"]).any()  # the caller's batch is not written to


def test_blank_camera_uses_the_authors_fill_values_with_their_invalid_points():
    out = blank_camera(random_batch(2, 1, SIZE), invalid_points="authors")
    # the authors' loader turns a NaN coordinate into 0 m: the point sits at the camera, range 0
    assert (out["points"] == 0).all() and (out["depth"] == 0).all()


# The camera reaches a net as points into a BEV (Seq-DeepIPC) or as the image alone (AIM-MT, Huang): one
# of each keeps the suite within CI's budget; every net's inputs go through the same two fills.
@pytest.mark.parametrize("model", ["seq_deepipc", "aim_mt"])
def test_under_the_probe_the_outputs_do_not_depend_on_the_camera(model):
    torch.manual_seed(0)
    net = build_net(model, **net_options(model, SIZE, None)).eval()
    probe = partial(blank_camera, invalid_points="nan")
    module = NavModule(net, weighting=partial(FixedWeights), protocol=PAPER_PROTOCOL, input_probe=probe)
    a, b = random_batch(2, 2, SIZE, seed=1), random_batch(2, 2, SIZE, seed=2)
    for key in ("route_points", "speed", "command"):
        b[key] = a[key]  # the same measurements, another scene
    b["rgb"] = a["rgb"].flip(-1)  # the same mean colour, so only the scene differs
    with torch.no_grad():
        out_a, out_b = module(a), module(b)
        plain = NavModule(net, weighting=partial(FixedWeights), protocol=PAPER_PROTOCOL)(a)
    for key in out_a:
        assert not torch.isnan(out_a[key]).any()  # an empty BEV and a flat frame are still inputs
        torch.testing.assert_close(out_a[key], out_b[key])
    assert any(not torch.equal(out_a[k], plain[k]) for k in out_a)  # the probe did change the inputs


def same_bits(a, b):
    """Equal bit for bit (NaN included): the same dtype, shape and bytes."""
    return (
        a.dtype == b.dtype
        and a.shape == b.shape
        and torch.equal(a.contiguous().view(torch.uint8), b.contiguous().view(torch.uint8))
    )


@pytest.mark.parametrize("invalid_points", ["nan", "authors"])
def test_blank_current_blanks_the_newest_frame_only(invalid_points):
    batch = random_batch(3, 3, SIZE, targets=True)
    before = {key: value.clone() for key, value in batch.items()}
    out = blank_current(batch, invalid_points=invalid_points)
    every = blank_camera(batch, invalid_points=invalid_points)
    for key in CAMERA_KEYS:
        assert out[key].shape == batch[key].shape and out[key].dtype == batch[key].dtype
        assert same_bits(out[key][:, :2], batch[key][:, :2])  # frames 0 and 1 as given
        assert same_bits(out[key][:, 2], every[key][:, 2])  # frame 2 as blank_camera blanks it
        assert not same_bits(out[key][:, 2], batch[key][:, 2])
    for key in ("route_points", "speed", "command", "seg", "waypoints", "control"):
        assert out[key] is batch[key]
    for key, value in before.items():
        assert same_bits(batch[key], value)  # the caller's batch is not written to


def test_blank_current_at_k_1_is_blank_camera():
    batch = random_batch(2, 1, SIZE)
    out, every = blank_current(batch, invalid_points="nan"), blank_camera(batch, invalid_points="nan")
    assert out.keys() == every.keys()
    assert all(same_bits(out[key], every[key]) for key in out)
    bound = make_probe("blank_current", "authors")
    assert (bound(batch)["points"] == 0).all()  # make_probe binds the data's invalid points


def test_a_misspelt_probe_is_refused_with_the_choices():
    assert check_probe(None) is None and check_probe("blank_camera") == "blank_camera"
    assert check_probe("blank_current") == "blank_current"
    choices = r"\['blank_camera', 'blank_current'\]"
    with pytest.raises(ValueError, match=rf"probe must be one of {choices} or null, got 'blank'"):
        check_probe("blank")


def test_a_test_set_names_its_probe_after_an_at_sign(tmp_path):
    (tmp_path / "test_routes").mkdir()
    sets = parse_sets({"real": str(tmp_path), "blank_camera": f"{tmp_path}@blank_camera"})
    assert sets["real"].probe is None and sets["blank_camera"].probe == "blank_camera"
    assert sets["real"].root == sets["blank_camera"].root == tmp_path.resolve()
    with pytest.raises(ValueError, match=r"probe 'dark' is not one of \['blank_camera', 'blank_current'\]"):
        parse_sets({"dark": f"{tmp_path}@dark"})


def _evaluate_cfg(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("evaluate", overrides=["ckpt_path=best.ckpt", *overrides])


def test_the_evaluation_builds_its_module_with_the_probe_it_names(tmp_path):
    net = build_net("deepipc", **net_options("deepipc", SIZE, None))
    assert build_module(_evaluate_cfg(), net, tmp_path).input_probe is None
    probed = build_module(_evaluate_cfg("probe=blank_camera", "variant=authors"), net, tmp_path)
    blank = probed.input_probe(random_batch(1, 1, SIZE))
    assert (blank["points"] == 0).all()  # the variant's own invalid points (authors: 0 m)
    current = build_module(_evaluate_cfg("probe=blank_current"), net, tmp_path).input_probe
    assert current.func is blank_current
    with pytest.raises(ValueError, match="probe must be one of"):
        build_module(_evaluate_cfg("probe=blank_cmaera"), net, tmp_path)
