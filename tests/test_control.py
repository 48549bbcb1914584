"""Tests for seqdeepipc.navigation.control: PID step values, Psi mapping, every blend branch, TorchScript parity."""

import math
import warnings

import numpy as np
import pytest
import torch

from seqdeepipc.navigation import control
from seqdeepipc.navigation.control import PID, Blender, ControlPolicy, PIDController


def t(*rows):
    return torch.tensor(rows, dtype=torch.float32)


def approx(x, y, tol=1e-6):
    f32 = torch.float32
    torch.testing.assert_close(torch.as_tensor(x, dtype=f32), torch.as_tensor(y, dtype=f32), atol=tol, rtol=0)


def script(module):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchScript deprecation notice
        return torch.jit.script(module)


# --------------------------------------------------------------------------------------- PID


def test_pid_hand_computed_sequence_with_zero_initialised_window():
    pid = PID(0.5, 0.25, 0.15, window=3)
    # windows [0,0,1] [0,1,1] [1,1,0] [1,0,-2]: mean 1/3 2/3 2/3 -1/3, derivative 1 0 -1 -2
    expected = [
        0.5 * 1 + 0.25 / 3 + 0.15 * 1,
        0.5 * 1 + 0.25 * 2 / 3 + 0.0,
        0.0 + 0.25 * 2 / 3 - 0.15,
        0.5 * -2 + 0.25 * -1 / 3 + 0.15 * -2,
    ]
    for e, out in zip([1.0, 1.0, 0.0, -2.0], expected):
        approx(pid(torch.tensor([e])), [out])
    approx(pid.window, [[1.0, 0.0, -2.0]])


def test_pid_authors_turn_gains_first_steps():
    pid = PID(*control.TURN_GAINS, window=control.PID_WINDOW)
    approx(pid(torch.tensor([1.0])), [0.5 + 0.25 / 15 + 0.15])  # integral is a MEAN over 15 slots
    approx(pid(torch.tensor([1.0])), [0.5 + 0.25 * 2 / 15])


def test_pid_reset_all_and_masked_and_batch_independence():
    errs = torch.tensor([[0.3, -1.0], [0.7, 2.0], [-0.2, 0.5]])  # steps x streams
    both = PID(1.5, 0.25, 0.5, window=4, batch=2)
    single = [PID(1.5, 0.25, 0.5, window=4), PID(1.5, 0.25, 0.5, window=4)]
    for e in errs:
        out = both(e)
        for b in range(2):
            approx(out[b : b + 1], single[b](e[b : b + 1]))
    both.reset(torch.tensor([True, False]))
    approx(both.window[0], torch.zeros(4))
    approx(both.window[1], single[1].window[0])
    both.reset()
    assert torch.count_nonzero(both.window) == 0
    fresh = PID(1.5, 0.25, 0.5, window=4, batch=2)
    approx(both(errs[0]), fresh(errs[0]))


def test_pid_shape_errors_resize_and_state_not_in_state_dict():
    pid = PID(1.0, 0.0, 0.0, window=5, batch=2)
    with pytest.raises(ValueError, match=r"error must have shape \(B,\) with B = 2"):
        pid(torch.zeros(3))
    pid.resize(3)
    assert pid.window.shape == (3, 5)
    approx(pid(torch.ones(3)), torch.ones(3))
    assert "window" not in pid.state_dict()
    with pytest.raises(ValueError, match="window must be >= 2"):
        PID(1.0, 0.0, 0.0, window=1)
    e = torch.ones(3, requires_grad=True)
    pid(e).sum().backward()
    assert not pid.window.requires_grad and e.grad is not None


# --------------------------------------------------------------------------------------- PIDController


def _ray(deg, r1=1.0, r2=2.0):
    """Two waypoints along a ray at `deg` (0 = right, 90 = ahead)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [[r1 * c, r1 * s], [r2 * c, r2 * s]]


def test_pid_controller_straight_ahead_speed_terms():
    ctl = PIDController(control_dim=3)
    wps = torch.tensor([[[0.0, 1.0], [0.0, 2.0], [0.0, 3.0]]])
    terms = ctl.terms(wps, torch.tensor([1.5]))
    approx(terms["angle_deg"], [90.0], tol=1e-4)
    approx(terms["desired_speed"], [1.75])
    e = 1.75 - 1.5
    approx(terms["forward"], [1.5 * e + 0.25 * e / 15 + 0.5 * e])
    approx(terms["u"], [[0.0, 1.5 * e + 0.25 * e / 15 + 0.5 * e, 0.0]])


@pytest.mark.parametrize(("turn_sign", "expected_theta"), [(-1.0, -0.5), (1.0, 0.5)])
def test_pid_controller_left_aim_turn_sign(turn_sign, expected_theta):
    ctl = PIDController(turn_sign=turn_sign)
    u = ctl(torch.tensor([_ray(100.0)]), torch.tensor([[1.75]]))  # speed B x 1 accepted
    # err = 10 deg * 0.075 = 0.75 -> 0.5*0.75 + 0.25*0.75/15 + 0.15*0.75 = 0.5 (positive = left)
    approx(ctl.turn.window[0, -1], 0.75)
    approx(u, [[0.0, 0.0, expected_theta]])  # desired 1.75 = speed -> forward 0


def test_pid_controller_behind_clips_and_four_channels():
    ctl = PIDController(control_dim=4, turn_sign=-1.0, batch=2)
    u = ctl(torch.tensor([[[1.0, -1.0], [1.0, -1.0]], [[-1.0, 0.5], [-1.0, 4.5]]]), torch.zeros(2))
    # aim behind-right: atan2 < 0 clipped to 0 deg -> err -6.75 -> turn -1 -> theta +1 (right)
    # aim ahead-left at 153.4 deg -> err 4.76 -> turn +1 -> theta -1; desired 7 -> forward 1
    approx(u, [[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, -1.0, 0.0]])


def test_pid_controller_input_errors():
    ctl = PIDController()
    with pytest.raises(ValueError, match="waypoints must be B x N x 2 with N >= 2"):
        ctl(torch.zeros(1, 1, 2), torch.zeros(1))
    with pytest.raises(ValueError, match="speed must be B or B x 1 with B = 1"):
        ctl(torch.zeros(1, 3, 2), torch.zeros(2))
    with pytest.raises(ValueError, match="control_dim must be 3"):
        PIDController(control_dim=2)


# --------------------------------------------------------------------------------------- blending


def test_blend_weights_from_loss_weights():
    assert control.blend_weights_from_loss_weights(1.0, 1.0, 1.0) == (0.5, 0.5)
    assert control.blend_weights_from_loss_weights(2.0, 1.0, 3.0) == pytest.approx((2 / 3, 2 / 5))
    with pytest.raises(ValueError, match="lw_str must be > 0"):
        control.blend_weights_from_loss_weights(1.0, 0.0, 1.0)


def test_paper_blend_truth_table():
    u_mlp = t([0.2, 0.6, -0.4], [0.2, 0.6, -0.4], [0.05, 0.05, 0.0], [0.05, 0.05, 0.0], [0.0, 0.0, 0.3])
    u_pid = t([0.0, 0.8, 0.2], [0.0, 0.05, 0.05], [0.0, 0.8, 0.2], [0.0, 0.05, 0.05], [0.0, 0.02, 0.3])
    u, branch = Blender("paper")(u_mlp, u_pid)
    approx(u, t([0.1, 0.7, -0.1], [0.2, 0.6, -0.4], [0.0, 0.8, 0.2], [0.0, 0.0, 0.0], [0.0, 0.01, 0.3]))
    # last row: forward 0.02 < eps but ||u_pid|| = 0.30 >= eps -> blended (the authors' gate would not)
    assert branch.tolist() == [3, 2, 1, 0, 3]
    assert (control.BRANCH_BOTH, control.BRANCH_MLP, control.BRANCH_PID, control.BRANCH_NONE) == (3, 2, 1, 0)


def test_paper_blend_beta_rows_and_four_channels():
    blender = Blender("paper", w_pid_lat=0.25, w_pid_lon=0.75)
    u, _ = blender(t([0.2, 0.6, -0.4, 0.4]), t([0.0, 0.8, 0.2, 0.0]))
    # lateral group (x, theta, ry) uses row 0: 0.75 mlp + 0.25 pid; forward y uses row 1: 0.25 / 0.75
    approx(u, t([0.15, 0.75, -0.25, 0.3]))


def test_paper_blend_threshold_is_inclusive_of_norm():
    u, branch = Blender("paper", eps=0.5)(
        t([0.3, 0.4, 0.0], [0.3, 0.39, 0.0]), t([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    )
    assert branch.tolist() == [2, 0]  # ||(0.3, 0.4)|| = 0.5 >= 0.5 -> active
    approx(u, t([0.3, 0.4, 0.0], [0.0, 0.0, 0.0]))


def test_authors_blend_every_branch():
    rows = [  # (u_mlp, u_pid, expected u, branch)
        ([0.3, 0.6, 0.05], [0.0, 0.8, 0.5], [0.3, 0.7, 0.5], 3),  # both throttles, only PID steers
        ([0.3, 0.6, -0.5], [0.0, 0.8, 0.05], [0.3, 0.7, -0.5], 3),  # both throttles, only MLP steers
        ([0.3, 0.6, -0.4], [0.0, 0.8, 0.2], [0.3, 0.7, -0.1], 3),  # both steer -> weighted
        ([0.3, 0.6, 0.05], [0.0, 0.8, -0.03], [0.3, 0.7, 0.01], 3),  # neither steers -> weighted
        ([0.3, 0.05, -0.6], [0.0, 0.8, 0.2], [0.3, 0.8, 0.2], 1),  # only PID throttle
        ([0.3, 0.6, -0.6], [0.0, 0.05, 0.2], [0.3, 0.6, -0.6], 2),  # only MLP throttle
        ([0.3, 0.05, -0.6], [0.0, 0.0, 0.9], [0.3, 0.0, 0.0], 0),  # neither throttle; x stays MLP
        ([-0.2, 1.4, -1.7], [0.0, 0.8, 0.05], [-0.2, 0.9, -1.0], 3),  # MLP yaw / forward clipped first
        ([0.1, -0.5, 0.7], [0.0, 0.8, 0.2], [0.1, 0.8, 0.2], 1),  # negative MLP forward clips to 0 -> off
    ]
    u, branch = Blender("authors")(t(*[r[0] for r in rows]), t(*[r[1] for r in rows]))
    approx(u, t(*[r[2] for r in rows]))
    assert branch.tolist() == [r[3] for r in rows]


def rb15_blend(u_mlp, u_pid, eps=0.1, w_pid_lat=0.5, w_pid_lon=0.5):
    """rb15 ``mlp_pid_control``'s clipping and blend, one row at a time in numpy (docs/authors_code.md)."""
    out = []
    for mlp, pid in zip(np.asarray(u_mlp, np.float64), np.asarray(u_pid, np.float64)):
        mlp_yaw = np.clip(mlp[2], -1.0, 1.0)
        mlp_fwd = np.clip(mlp[1], 0.0, 1.0)
        mlp_x = np.clip(mlp[0], -1.0, 1.0)
        pid_fwd, pid_yaw = pid[1], pid[2]
        if pid_fwd >= eps and mlp_fwd >= eps:
            pid_steers, mlp_steers = abs(pid_yaw) >= eps, abs(mlp_yaw) >= eps
            if pid_steers and not mlp_steers:
                yaw = pid_yaw
            elif mlp_steers and not pid_steers:
                yaw = mlp_yaw
            else:
                yaw = w_pid_lat * pid_yaw + (1.0 - w_pid_lat) * mlp_yaw
            fwd = w_pid_lon * pid_fwd + (1.0 - w_pid_lon) * mlp_fwd
        elif pid_fwd >= eps:
            yaw, fwd = pid_yaw, pid_fwd
        elif mlp_fwd >= eps:
            yaw, fwd = mlp_yaw, mlp_fwd
        else:
            yaw, fwd = 0.0, 0.0
        out.append([mlp_x, fwd, yaw])
    return np.array(out)


# Every branch of the blend, each with an MLP x above 1 (a ReLU head's 2u - 1 reaches 2 and more), below
# -1 (another head's) and in range.
_BRANCH_PAIRS = [  # (MLP forward, yaw), (PID forward, yaw)
    ((0.6, 0.05), (0.8, 0.5)),
    ((0.6, -0.5), (0.8, 0.05)),
    ((0.6, -0.4), (0.8, 0.2)),
    ((0.6, 0.05), (0.8, -0.03)),
    ((0.05, -0.6), (0.8, 0.2)),
    ((0.6, -0.6), (0.05, 0.2)),
    ((0.05, -0.6), (0.0, 0.9)),
    ((1.4, -1.7), (0.8, 0.05)),
]
_MLP_X = [2.0, 1.3, 1.0, 0.3, -0.7, -1.0, -1.6]


def _authors_inputs():
    u_mlp = [[x, f, y] for x in _MLP_X for (f, y), _ in _BRANCH_PAIRS]
    u_pid = [[0.0, f, y] for _ in _MLP_X for _, (f, y) in _BRANCH_PAIRS]
    return u_mlp, u_pid


def test_authors_blend_equals_the_rb15_rule_with_the_mlp_x_clipped():
    u_mlp, u_pid = _authors_inputs()
    expected = rb15_blend(u_mlp, u_pid)
    for blender in (Blender("authors"), script(Blender("authors"))):
        u, _ = blender(t(*u_mlp), t(*u_pid))
        approx(u, expected)
    expected = rb15_blend(u_mlp, u_pid, w_pid_lat=0.25, w_pid_lon=0.75)
    approx(Blender("authors", w_pid_lat=0.25, w_pid_lon=0.75)(t(*u_mlp), t(*u_pid))[0], expected)


def test_authors_blend_never_passes_an_mlp_x_outside_unit_range():
    # Before the fix x went through as it was: 2.0 in, 2.0 out (1.0 too far right).
    u_mlp, u_pid = _authors_inputs()
    u, _ = Blender("authors")(t(*u_mlp), t(*u_pid))
    clipped = [max(-1.0, min(1.0, x)) for x in _MLP_X for _ in _BRANCH_PAIRS]
    approx(u[:, 0], torch.tensor(clipped))
    u4, _ = Blender("authors")(t([2.0, 0.6, 0.2, 1.5]), t([0.0, 0.8, 0.2, 0.0]))
    approx(u4, t([1.0, 0.7, 0.2, 1.5]))  # x clipped; ry, which rb15 does not have, stays the MLP's


def test_authors_blend_weights_and_four_channels():
    u, _ = Blender("authors", w_pid_lat=0.25, w_pid_lon=0.75)(
        t([0.3, 0.6, -0.4, 0.9]), t([0.0, 0.8, 0.2, 0.0])
    )
    approx(u, t([0.3, 0.75, -0.25, 0.9]))  # yaw 0.25*0.2 + 0.75*-0.4, forward 0.75*0.8 + 0.25*0.6; ry = MLP


def test_pid_only_and_mlp_only():
    u_pid = t([0.0, 0.05, 0.7], [0.0, 0.5, 0.7])
    u, branch = Blender("pid_only")(None, u_pid)
    approx(u, t([0.0, 0.0, 0.0], [0.0, 0.5, 0.7]))
    assert branch.tolist() == [0, 1]
    u_mlp = t([0.3, -0.2, 0.1])
    u, branch = Blender("mlp_only")(u_mlp, None)
    approx(u, u_mlp)
    assert branch.tolist() == [2]


def test_blender_errors():
    with pytest.raises(ValueError, match="policy must be one of"):
        Blender("average")
    with pytest.raises(ValueError, match=r"u_mlp is required \(use policy='pid_only'\)"):
        Blender("paper")(None, t([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="same shape"):
        Blender("authors")(t([0.0, 1.0, 0.0]), t([0.0, 1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"u_pid must be B x 3 \(x, y, theta\) or B x 4"):
        Blender("paper")(t([0.0, 1.0]), t([0.0, 1.0]))
    with pytest.raises(ValueError, match="w_pid_lon must lie in"):
        Blender("paper", w_pid_lon=1.5)


# --------------------------------------------------------------------------------------- policy


def test_control_policy_variants_and_reset():
    wps = torch.tensor([_ray(100.0)])
    mlp = t([0.0, 0.6, -0.4])
    speed = torch.tensor([1.5])
    paper, authors = ControlPolicy("paper"), ControlPolicy("authors")
    u_p, diag = paper(wps, mlp, speed)
    u_a, _ = authors(wps, mlp, speed)
    turn = 0.5  # err 0.75 as in test_pid_controller_left_aim_turn_sign
    e = 1.75 - 1.5
    fwd = 1.5 * e + 0.25 * e / 15 + 0.5 * e
    approx(diag["u_pid"], [[0.0, fwd, -turn]])
    approx(u_p, [[0.0, 0.5 * fwd + 0.3, 0.5 * -turn - 0.2]])  # both active, paper per-channel blend
    approx(u_a, [[0.0, 0.5 * fwd + 0.3, 0.5 * turn - 0.2]])  # authors: raw PID sign into yaw
    assert set(diag) == {"u_pid", "turn", "forward", "angle_deg", "desired_speed", "u_mlp", "branch"}
    paper(wps, mlp, speed)
    paper.reset()
    approx(paper(wps, mlp, speed)[0], u_p)


def test_control_policy_pid_only_and_mlp_only():
    aim = ControlPolicy("paper", control_dim=4, controller="pid_only")
    u, diag = aim(torch.tensor([_ray(90.0, 1.0, 2.0)]), None, torch.zeros(1))
    approx(u, [[0.0, 1.0, 0.0, 0.0]])  # desired 1.75 from rest -> forward saturates at 1
    assert diag["branch"].tolist() == [1] and "u_mlp" not in diag
    huang = ControlPolicy("authors", controller="mlp_only")
    u, diag = huang(None, t([0.1, 0.2, 0.3]), None)
    approx(u, t([0.1, 0.2, 0.3]))
    assert "u_pid" not in diag
    with pytest.raises(ValueError, match="waypoints and speed are required"):
        ControlPolicy()(None, t([0.1, 0.2, 0.3]), None)


# --------------------------------------------------------------------------------------- TorchScript


@pytest.mark.parametrize(
    "make",
    [
        lambda: ControlPolicy("paper", batch=3),
        lambda: ControlPolicy("authors", control_dim=4, batch=3),
        lambda: ControlPolicy("paper", controller="pid_only", batch=3),
    ],
)
def test_torchscript_policy_matches_eager(make):
    eager, scripted = make(), script(make())
    gen = torch.Generator().manual_seed(0)
    c = eager.control_dim
    for step in range(6):
        wps = torch.cumsum(
            torch.rand(3, 5, 2, generator=gen) * torch.tensor([1.0, 1.5]) - torch.tensor([0.5, 0.0]), 1
        )
        mlp = torch.rand(3, c, generator=gen) * 2 - 1
        speed = torch.rand(3, generator=gen) * 2
        if step == 3:
            eager.reset(torch.tensor([True, False, True]))
            scripted.reset(torch.tensor([True, False, True]))
        u_e, d_e = eager(wps, mlp, speed)
        u_s, d_s = scripted(wps, mlp, speed)
        assert torch.equal(u_e, u_s)
        assert d_e.keys() == d_s.keys() and all(torch.equal(d_e[k], d_s[k]) for k in d_e)


def test_torchscript_pid_and_blenders_match_eager():
    pid_e, pid_s = PID(0.5, 0.25, 0.15, batch=2), script(PID(0.5, 0.25, 0.15, batch=2))
    for e in torch.randn(20, 2, generator=torch.Generator().manual_seed(1)):
        assert torch.equal(pid_e(e), pid_s(e))
    pid_s.resize(1)
    assert pid_s.window.shape == (1, 15)
    gen = torch.Generator().manual_seed(2)
    # scale patterns (small, large) x (small, large) so that every gate combination occurs
    scale_mlp = torch.tensor([0.1, 1.0, 0.1, 1.0]).repeat(16).unsqueeze(1)
    scale_pid = torch.tensor([0.1, 0.1, 1.0, 1.0]).repeat(16).unsqueeze(1)
    u_mlp = (torch.rand(64, 3, generator=gen) * 0.4 - 0.1) * scale_mlp
    u_pid = (torch.rand(64, 3, generator=gen) * 0.4 - 0.1) * scale_pid
    for policy in ("paper", "authors", "pid_only", "mlp_only"):
        b_e, b_s = Blender(policy), script(Blender(policy))
        (u1, br1), (u2, br2) = b_e(u_mlp, u_pid), b_s(u_mlp, u_pid)
        assert torch.equal(u1, u2) and torch.equal(br1, br2)
        if policy in ("paper", "authors"):
            assert set(br1.tolist()) == {0, 1, 2, 3}  # the random inputs reach every branch
