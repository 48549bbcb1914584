"""``fusion_pool``: the fusion's global average pool (the authors') or every cell of the f8 map kept."""

from __future__ import annotations

import pytest
import torch

from seqdeepipc.nets import build_net

pytestmark = pytest.mark.usefixtures("one_thread")

# the authors' fusion widths (Conv1x1 -> C, Linear C -> hidden) and their counts at the default 128 x 256
FUSION = {"seq_deepipc": (320, 192, 12_290_648), "deepipc": (384, 232, 20_952_567)}


def n_params(net) -> int:
    return sum(p.numel() for p in net.parameters())


@pytest.mark.parametrize("model", sorted(FUSION))
@pytest.mark.parametrize(("rows", "cols"), [(128, 256), (64, 128)])
def test_flatten_widens_only_the_fusion_linear_by_one_block_per_extra_cell(model, rows, cols):
    width, hidden, authors = FUSION[model]
    cells = (rows // 32) * (cols // 32)
    with torch.device("meta"):  # the modules and their shapes; no weights needed
        gap = build_net(model, bev_rows=rows, bev_cols=cols)
        flat = build_net(model, bev_rows=rows, bev_cols=cols, fusion_pool="flatten")
    if (rows, cols) == (128, 256):
        assert n_params(gap) == authors
    assert n_params(flat) - n_params(gap) == width * hidden * (cells - 1)
    assert flat.state_dict().keys() == gap.state_dict().keys()  # fusion.0 / fusion.3 keep their names
    assert tuple(flat.fusion[3].weight.shape) == (hidden, width * cells)
    assert flat.config["fusion_pool"] == "flatten"


def inputs(b: int = 2, hw=(64, 128)) -> dict:
    g = torch.Generator().manual_seed(0)
    return {
        "rgb": torch.rand(b, 1, 3, *hw, generator=g, dtype=torch.float64) * 255,
        "points": torch.randn(b, 1, 2, *hw, generator=g, dtype=torch.float64) * 5,
        "route_points": torch.randn(b, 2, 2, generator=g, dtype=torch.float64) * 20,
        "speed": torch.rand(b, 1, generator=g, dtype=torch.float64),
        "command": torch.tensor([0, 2]),
    }


def test_flatten_with_the_mean_spread_over_the_cells_is_the_authors_net():
    """The pool is a Linear over the cells with weight 1 / cells each: a flatten net whose Linear
    repeats the authors' weight / cells per cell gives the authors' outputs exactly (float64)."""
    gap = build_net("seq_deepipc", bev_rows=64, bev_cols=128).double().eval()
    flat = build_net("seq_deepipc", bev_rows=64, bev_cols=128, fusion_pool="flatten").double().eval()
    state = gap.state_dict()
    cells = 2 * 4
    # Flatten of C x H x W puts channel c's cells at c * cells + j
    state["fusion.3.weight"] = state["fusion.3.weight"].repeat_interleave(cells, dim=1) / cells
    flat.load_state_dict(state)
    batch = inputs()
    with torch.no_grad():
        ours, theirs = flat(batch), gap(batch)
    for key in ("waypoints", "control"):
        torch.testing.assert_close(ours[key], theirs[key], rtol=0, atol=1e-12)
    # where the cells differ, so do the outputs: the same weight on one cell only is not the mean
    state["fusion.3.weight"] = torch.zeros_like(state["fusion.3.weight"])
    state["fusion.3.weight"][:, ::cells] = gap.state_dict()["fusion.3.weight"]
    flat.load_state_dict(state)
    with torch.no_grad():
        assert not torch.allclose(flat(batch)["waypoints"], theirs["waypoints"])


def test_an_unknown_pool_is_refused_by_name():
    with pytest.raises(
        ValueError, match=r"deepipc: fusion_pool must be one of \['gap', 'flatten'\], got 'max'"
    ):
        build_net("deepipc", fusion_pool="max")
