"""``route_point_scale``: the route points enter the GRU in units of that many metres; 1 = the authors."""

from __future__ import annotations

import pytest
import torch

from seqdeepipc.nets import build_net

pytestmark = pytest.mark.usefixtures("one_thread")


def inputs(k: int = 1, b: int = 2, hw=(32, 64)) -> dict:
    g = torch.Generator().manual_seed(0)
    return {
        "rgb": torch.rand(b, k, 3, *hw, generator=g, dtype=torch.float64) * 255,
        "points": torch.randn(b, k, 2, *hw, generator=g, dtype=torch.float64) * 5,
        "route_points": torch.randn(b, 2, 2, generator=g, dtype=torch.float64) * 20,
        "speed": torch.rand(b, 1, generator=g, dtype=torch.float64),
        "command": torch.tensor([0, 2]),
    }


SIZE = {"bev_rows": 32, "bev_cols": 64}


@pytest.mark.parametrize("model", ["seq_deepipc", "deepipc", "blind"])
def test_a_scaled_net_on_scaled_points_is_the_authors_net(model):
    """Dividing inside the net by s equals the authors' net fed points already divided by s: the same
    state dict, the same outputs (float64, eval mode). The blind net reads them alike, so a camera gain
    compares nets that see the same route inputs."""
    size = {} if model == "blind" else SIZE
    authors = build_net(model, **size).double().eval()
    scaled = build_net(model, **size, route_point_scale=10.0).double().eval()
    assert scaled.state_dict().keys() == authors.state_dict().keys()
    scaled.load_state_dict(authors.state_dict())
    batch = inputs()
    with torch.no_grad():
        ours = scaled(batch)
        theirs = authors({**batch, "route_points": batch["route_points"] / 10})
        plain = authors(batch)
    for key in ("waypoints", "control"):
        torch.testing.assert_close(ours[key], theirs[key], rtol=0, atol=1e-12)
    assert not torch.allclose(ours["waypoints"], plain["waypoints"])  # the switch does something
    assert scaled.config["route_point_scale"] == 10.0


@pytest.mark.slow  # the export tests script the nets in the fast suite
def test_the_switch_survives_torchscript():
    net = build_net("seq_deepipc", bev_rows=32, bev_cols=64, route_point_scale=10.0).eval()
    scripted = torch.jit.script(net)
    batch = {k: (v.float() if v.is_floating_point() else v) for k, v in inputs().items()}
    with torch.no_grad():
        torch.testing.assert_close(scripted(batch)["waypoints"], net(batch)["waypoints"])


@pytest.mark.parametrize("model", ["seq_deepipc", "blind"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), True])
def test_a_scale_that_is_not_positive_is_refused(model, bad):
    with pytest.raises(ValueError, match=f"{model}: route_point_scale must be a positive number, got {bad}"):
        build_net(model, route_point_scale=bad)
