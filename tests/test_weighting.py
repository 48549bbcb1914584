"""Task weighting: MGN as coded against a hand-computed step, GradNorm on a toy problem, bookkeeping."""

from __future__ import annotations

import math

import pytest
import torch

from seqdeepipc.training.weighting import PAPER_GROUPS, FixedWeights, GradNorm, MGNAsCoded


class TwoParamModel(torch.nn.Module):
    """L_seg = 3 p1^2 (shared param p1), L_waypoints = p2^2 (shared param p2)."""

    def __init__(self, p1: float, p2: float) -> None:
        super().__init__()
        self.p1 = torch.nn.Parameter(torch.tensor(p1))
        self.p2 = torch.nn.Parameter(torch.tensor(p2))

    def losses(self) -> dict[str, torch.Tensor]:
        return {"seg": 3 * self.p1**2, "waypoints": self.p2**2}

    def shared(self) -> dict[str, torch.Tensor]:
        return {"seg": self.p1, "waypoints": self.p2}


def run_last_batch(weighting, model, lr=None):
    """The LightningModule's last-batch sequence: zero grads, total.backward(retain_graph), weight step."""
    losses = model.losses()
    total = weighting.total(losses)
    model.zero_grad()
    total.backward(retain_graph=True)
    return weighting.on_last_batch(losses, model.shared(), total, lr=lr)


def test_mgn_as_coded_step_by_hand():
    mgn = MGNAsCoded(["seg", "waypoints"])
    mgn.on_epoch_start()
    mgn.on_first_batch(TwoParamModel(1.0, 1.0).losses())  # L(0) = (3, 1)
    model = TwoParamModel(0.5, 2.0)  # last batch: L = (0.75, 4)
    lr = 0.01
    diag = run_last_batch(mgn, model, lr=lr)

    g = [6 * 0.5, 2 * 2.0]  # |dL_i/dp_i|
    g_bar = sum(g) / 2
    rel = [0.75 / 3, 4 / 1]
    r = [x / (sum(rel) / 2) for x in rel]
    c = [(g_bar * ri) ** 1.5 for ri in r]  # (G_bar r)^alpha, as coded
    assert diag["gnorm_seg"] == pytest.approx(g[0])
    assert diag["gnorm_waypoints"] == pytest.approx(g[1])
    assert diag["gtarget_seg"] == pytest.approx(c[0], rel=1e-5)
    assert diag["gtarget_waypoints"] == pytest.approx(c[1], rel=1e-5)
    assert diag["loss_ratio_waypoints"] == pytest.approx(r[1], rel=1e-6)
    assert diag["lgrad"] == pytest.approx(abs(g[0] - c[0]) + abs(g[1] - c[1]), rel=1e-5)
    # weights: w_i - lr L_i (the gradient of total w.r.t. w_i), then renormalised to sum 2
    stepped = [1 - lr * 0.75, 1 - lr * 4.0]
    assert mgn.weights().tolist() == pytest.approx(stepped, rel=1e-6)
    assert diag["weight_grad_seg"] == pytest.approx(0.75)
    mgn.on_epoch_end()
    expected = [w * 2 / sum(stepped) for w in stepped]
    assert mgn.weights().tolist() == pytest.approx(expected, rel=1e-6)
    assert mgn.weights().sum().item() == pytest.approx(2.0)
    assert mgn.weights_at_epoch_start().tolist() == [1.0, 1.0]
    # as coded, L_grad.backward() adds d/dp |G - C| to the model's gradients:
    # p1: w1 * 6 p1 + sign(G1 - C1) * 6 ; p2: w2 * 2 p2 + sign(G2 - C2) * 2
    assert model.p1.grad.item() == pytest.approx(1 * 3.0 + math.copysign(6.0, g[0] - c[0]))
    assert model.p2.grad.item() == pytest.approx(1 * 4.0 + math.copysign(2.0, g[1] - c[1]))


def test_mgn_without_second_order_leaves_model_grads_alone():
    mgn = MGNAsCoded(["seg", "waypoints"], second_order_into_model=False)
    mgn.on_first_batch(TwoParamModel(1.0, 1.0).losses())
    model = TwoParamModel(0.5, 2.0)
    run_last_batch(mgn, model, lr=0.01)
    assert model.p1.grad.item() == pytest.approx(3.0)
    assert model.p2.grad.item() == pytest.approx(4.0)
    assert mgn.weights().tolist() == pytest.approx([1 - 0.01 * 0.75, 1 - 0.01 * 4.0])


def test_mgn_gradient_loss_does_not_depend_on_weights():
    mgn = MGNAsCoded(["seg", "waypoints"], init=[0.5, 3.0])
    model = TwoParamModel(0.5, 2.0)
    mgn.on_first_batch(TwoParamModel(1.0, 1.0).losses())
    lgrad, norms, _, _ = mgn.grad_loss(model.losses(), model.shared())
    (dw,) = torch.autograd.grad(lgrad, mgn.w, allow_unused=True)
    assert dw is None or torch.count_nonzero(dw) == 0
    assert norms.tolist() == pytest.approx([3.0, 4.0])  # unweighted, whatever w is
    grad_norm = GradNorm(["seg", "waypoints"], init=[0.5, 3.0])
    grad_norm.on_first_batch(TwoParamModel(1.0, 1.0).losses())
    lgrad, weighted, _, _ = grad_norm.grad_loss(model.losses(), model.shared())
    assert weighted.tolist() == pytest.approx([0.5 * 3.0, 3.0 * 4.0])
    (dw,) = torch.autograd.grad(lgrad, grad_norm.w)
    assert torch.count_nonzero(dw) == 2


def test_mgn_uses_its_own_lr_when_none_is_given():
    mgn = MGNAsCoded(["seg", "waypoints"], lr=0.1)
    mgn.on_first_batch(TwoParamModel(1.0, 1.0).losses())
    run_last_batch(mgn, TwoParamModel(0.5, 2.0))
    assert mgn.weights().tolist() == pytest.approx([1 - 0.1 * 0.75, 1 - 0.1 * 4.0])


def toy_epoch(weighting, theta, a, b):
    """One one-batch epoch of L1 = 4 |theta - a|^2, L2 = |theta - b|^2 with a shared theta."""
    losses = {"seg": 4 * (theta - a).square().sum(), "control": (theta - b).square().sum()}
    weighting.on_epoch_start()
    weighting.on_first_batch(losses)
    total = weighting.total(losses)
    theta.grad = None
    total.backward(retain_graph=True)
    diag = weighting.on_last_batch(losses, {"seg": theta, "control": theta}, total, lr=1e-4)
    weighting.on_epoch_end()
    return diag


def test_gradnorm_balances_weighted_gradient_norms():
    theta = torch.nn.Parameter(torch.zeros(2))
    a, b = torch.tensor([0.25, 0.0]), torch.tensor([0.0, -0.25])  # |grad L1| = 2, |grad L2| = 0.5
    gn = GradNorm(["seg", "control"], lr=0.05)
    first = toy_epoch(gn, theta, a, b)
    assert first["gnorm_seg"] / first["gnorm_control"] == pytest.approx(4.0)
    ratios = []
    for _ in range(40):
        d = toy_epoch(gn, theta, a, b)
        ratios.append(d["gnorm_seg"] / d["gnorm_control"])
        assert gn.weights().sum().item() == pytest.approx(2.0)
    # balance w1 * 2 = w2 * 0.5 with w1 + w2 = 2 is (0.4, 1.6); the sign steps oscillate around it
    w1, w2 = gn.weights().tolist()
    assert abs(w1 - 0.4) < 0.1 and abs(w2 - 1.6) < 0.1
    assert all(0.8 < r < 1.25 for r in ratios[-8:])
    # the weights' gradient did not touch the model: theta's grad is that of total alone
    expected = gn.weights_at_epoch_start()[0] * 8 * (theta - a) + gn.weights_at_epoch_start()[1] * 2 * (
        theta - b
    )
    assert torch.allclose(theta.grad, expected.detach())


def test_gradnorm_initial_loss_run_keeps_the_first_reference():
    gn = GradNorm(["seg", "waypoints"], initial_loss="run")
    gn.on_first_batch(TwoParamModel(1.0, 1.0).losses())
    gn.on_first_batch(TwoParamModel(2.0, 2.0).losses())
    assert gn.loss0.tolist() == [3.0, 1.0]
    per_epoch = GradNorm(["seg", "waypoints"])
    per_epoch.on_first_batch(TwoParamModel(1.0, 1.0).losses())
    per_epoch.on_first_batch(TwoParamModel(2.0, 2.0).losses())
    assert per_epoch.loss0.tolist() == [12.0, 4.0]


def test_fixed_weights_total_and_hooks():
    fixed = FixedWeights(["seg", "control"], weights={"seg": 2.0, "control": 10.0, "depth": 5.0})
    losses = {"seg": torch.tensor(0.5), "control": torch.tensor(0.25)}
    assert fixed.total(losses).item() == pytest.approx(2 * 0.5 + 10 * 0.25)
    assert not fixed.adaptive and fixed.on_last_batch(losses, {}) == {}
    fixed.on_epoch_end()
    assert fixed.weights().tolist() == [2.0, 10.0]
    assert "w" in dict(fixed.named_buffers()) and not list(fixed.parameters())


def test_groups_weight_perception_as_one_task():
    tasks = ["seg", "depth", "waypoints", "control"]
    mgn = MGNAsCoded(tasks, groups=PAPER_GROUPS)
    assert mgn.tasks == ["percep", "waypoints", "control"]
    losses = {"seg": torch.tensor(1.0), "depth": torch.tensor(2.0), "waypoints": torch.tensor(3.0)}
    losses["control"] = torch.tensor(4.0)
    with torch.no_grad():
        mgn.w.copy_(torch.tensor([0.5, 1.0, 2.0]))
    assert mgn.total(losses).item() == pytest.approx(0.5 * 3 + 3 + 8)
    no_depth = FixedWeights(["seg", "waypoints", "control"], groups=PAPER_GROUPS)
    assert no_depth.members == {"percep": ["seg"], "waypoints": ["waypoints"], "control": ["control"]}
    with pytest.raises(ValueError, match=r"missing \['control'\]"):
        FixedWeights(tasks, groups={"percep": ["seg", "depth"], "waypoints": ["waypoints"]})


def test_errors_are_clear():
    with pytest.raises(ValueError, match=r"give no value for \['control'\]"):
        FixedWeights(["seg", "control"], weights={"seg": 1.0})
    with pytest.raises(ValueError, match="weights must be > 0"):
        FixedWeights(["seg"], weights=[0.0])
    fixed = FixedWeights(["seg", "control"])
    with pytest.raises(
        ValueError, match=r"losses for \['seg'\] given, expected exactly \['control', 'seg'\]"
    ):
        fixed.total({"seg": torch.tensor(1.0)})
    mgn = MGNAsCoded(["seg", "waypoints"])
    model = TwoParamModel(1.0, 1.0)
    with pytest.raises(ValueError, match="on_first_batch was not called"):
        run_last_batch(mgn, model)
    mgn.on_first_batch(model.losses())
    with pytest.raises(ValueError, match=r"no shared parameter for 'waypoints'.*got \['seg'\]"):
        mgn.on_last_batch(model.losses(), {"seg": model.p1})
    with pytest.raises(ValueError, match="seg loss does not depend on its shared parameter"):
        mgn.grad_loss(model.losses(), {"seg": model.p2, "waypoints": model.p2})


def test_mgn_needs_the_retained_graph():
    mgn = MGNAsCoded(["seg", "waypoints"])
    model = TwoParamModel(1.0, 1.0)
    mgn.on_first_batch(model.losses())
    losses = model.losses()
    total = mgn.total(losses)
    total.backward()  # no retain_graph
    with pytest.raises(ValueError, match=r"call total.backward\(retain_graph=True\) on the last batch"):
        mgn.on_last_batch(losses, model.shared(), total)


def test_weights_survive_a_state_dict_round_trip():
    mgn = MGNAsCoded(["seg", "waypoints"])
    mgn.on_first_batch(TwoParamModel(1.0, 1.0).losses())
    run_last_batch(mgn, TwoParamModel(0.5, 2.0), lr=0.01)
    restored = MGNAsCoded(["seg", "waypoints"])
    restored.load_state_dict(mgn.state_dict())
    assert torch.equal(restored.weights(), mgn.weights())
    assert torch.equal(restored.loss0, mgn.loss0)


@pytest.mark.parametrize("cls", [MGNAsCoded, GradNorm])
def test_the_adaptive_weightings_take_their_options_by_keyword_only(cls):
    # a positional initial-weight list must not land in the subclass's own first option
    with pytest.raises(TypeError, match="positional argument"):
        cls(["seg", "waypoints"], [0.5, 3.0])
