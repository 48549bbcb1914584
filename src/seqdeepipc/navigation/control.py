"""Low-level control: the authors' PID on predicted waypoints, the mapping to the robot, and blending.

Pure torch and TorchScript-friendly (the onboard runtime scripts it): typed attributes, the PID
window is a B x n tensor, batch-wise branches are ``torch.where``. State persists across frames
until :meth:`reset` (per route; the authors never reset, docs/authors_code.md#pid-and-blending).

Control vector u: C = 3 (x lateral, y forward, theta yaw) or C = 4 joystick (lx, ly, rx, ry),
the Go2 convention: negative x / rx = left (docs/frames.md#control-vector; paper Fig. 5).

Switches (``variant`` presets in :class:`ControlPolicy`):

- ``turn_sign``: the turn PID is positive for an aim point to the LEFT
  (docs/authors_code.md#pid-and-blending). ``-1.0`` (paper) makes theta_PID follow the joystick
  convention (left negative); ``+1.0`` (authors) feeds the raw PID output
  into the yaw channel as rb15 does, i.e. with the opposite sign to the MLP's.
- ``Blender.policy``: ``"paper"`` (eq. "blend": norm gating, per-channel beta blend),
  ``"authors"`` (rb15 ``mlp_pid_control``, xr14 ``one_of`` branches), ``"pid_only"``
  (AIM-MT, docs/authors_code.md#networks), ``"mlp_only"`` (Huang et al.).
"""

import math
from typing import Dict, Optional, Tuple

import torch
from torch import Tensor, nn

# docs/authors_code.md#pid-and-blending (xr14 config, reused by rb15 and aim_mt): (K_P, K_I, K_D), window n.
TURN_GAINS = (0.5, 0.25, 0.15)
SPEED_GAINS = (1.5, 0.25, 0.5)
PID_WINDOW = 15
ERR_ANGLE_MUL = 0.075  # aim-angle error (degrees) -> turn PID input
DES_SPEED_MUL = 1.75  # desired speed = 1.75 * ||wp[1] - wp[0]|| (waypoints 1 s apart)
MAX_THROTTLE = 1.0  # PID forward output clipped to [0, MAX_THROTTLE]
MIN_ACT_THRT = 0.1  # `min_act_thrt`: gating threshold of the authors' blend (and the paper's epsilon)
BLEND_WEIGHT_PID = 0.5  # rb15 fixes cw_pid = cw_mlp = 0.5; xr14 derives it from lws = [1, 1, 1]

# Turn-sign presets (see module docstring).
TURN_SIGN_PAPER = -1.0
TURN_SIGN_AUTHORS = 1.0

# Blend branch codes returned by Blender (diagnostics; the authors' "intervention" flag).
BRANCH_NONE = 0  # neither controller active -> zeros
BRANCH_PID = 1  # only the PID active
BRANCH_MLP = 2  # only the MLP active
BRANCH_BOTH = 3  # both active -> blend

POLICIES = ("paper", "authors", "pid_only", "mlp_only")


def blend_weights_from_loss_weights(lw_wp: float, lw_str: float, lw_thr: float) -> Tuple[float, float]:
    """PID weights (steering/lateral, throttle/forward) from task loss weights.

    xr14's rule (docs/authors_code.md#pid-and-blending).

    cw_pid = [lw_wp / (lw_wp + lw_str), lw_wp / (lw_wp + lw_thr)]; the MLP gets 1 - cw_pid.
    """
    for name, v in (("lw_wp", lw_wp), ("lw_str", lw_str), ("lw_thr", lw_thr)):
        if not v > 0:
            raise ValueError(f"blend_weights_from_loss_weights: {name} must be > 0, got {v!r}")
    return lw_wp / (lw_wp + lw_str), lw_wp / (lw_wp + lw_thr)


class PID(nn.Module):
    """The authors' windowed PID on B independent error streams (docs/authors_code.md#pid-and-blending).

    Each step appends the error to a window initialised with zeros (length n, oldest first);
    integral = MEAN of the window, derivative = newest - previous;
    out = kp * e + ki * integral + kd * derivative. The window is a non-persistent B x n buffer
    (runtime state, not weights), shifted by one each step.
    """

    def __init__(self, kp: float, ki: float, kd: float, window: int = PID_WINDOW, batch: int = 1) -> None:
        super().__init__()
        if window < 2:
            raise ValueError(f"PID: window must be >= 2 (the derivative needs two entries), got {window}")
        if batch < 1:
            raise ValueError(f"PID: batch must be >= 1, got {batch}")
        self.kp: float = float(kp)
        self.ki: float = float(ki)
        self.kd: float = float(kd)
        self.n: int = int(window)
        self.register_buffer("window", torch.zeros(batch, window), persistent=False)

    @torch.jit.export
    def reset(self, mask: Optional[Tensor] = None) -> None:
        """Zero the window of every stream, or only where the bool ``mask`` (B) is true."""
        if mask is None:
            self.window.zero_()
        else:
            keep = (~mask.to(torch.bool)).to(self.window.dtype).unsqueeze(1)
            self.window.mul_(keep)

    @torch.jit.export
    def resize(self, batch: int) -> None:
        """Start fresh with ``batch`` streams (all windows zero)."""
        if batch < 1:
            raise ValueError("PID.resize: batch must be >= 1, got " + str(batch))
        self.window = torch.zeros(batch, self.n, dtype=self.window.dtype, device=self.window.device)

    def forward(self, error: Tensor) -> Tensor:
        """One step for every stream: ``error`` of shape B -> output of shape B."""
        if error.dim() != 1 or error.shape[0] != self.window.shape[0]:
            raise ValueError(
                "PID.step: error must have shape (B,) with B = "
                + str(self.window.shape[0])
                + " (the PID's batch; call resize to change it), got "
                + str(list(error.shape))
            )
        e = error.to(self.window.dtype)
        old = self.window
        # Computed from the old window and the live error, so autograd (if any) sees e directly;
        # the stored window is detached so no graph is kept across frames.
        integral = (old[:, 1:].sum(dim=1) + e) / float(self.n)
        derivative = e - old[:, -1]
        self.window.copy_(torch.cat([old[:, 1:], e.detach().unsqueeze(1)], dim=1))
        return self.kp * e + self.ki * integral + self.kd * derivative

    @torch.jit.export
    def step(self, error: Tensor) -> Tensor:
        """Alias of forward."""
        return self.forward(error)


class PIDController(nn.Module):
    """Turn and speed PIDs on the predicted waypoints, mapped to the robot control (paper Psi).

    aim = (w1 + w2) / 2; angle = clip(atan2(aim_y, aim_x), 0, pi) in degrees (90 = straight);
    turn = clip(PID_turn((angle - 90) * 0.075), -1, 1) (positive = aim to the left);
    desired = 1.75 * ||w2 - w1|| (the paper's v_ref = gamma ||w1 - w2||, the same norm);
    forward = clip(PID_speed(desired - speed), 0, 1).
    Psi: x = 0, y = forward, theta = turn_sign * turn (C = 4: lx = 0, ly = forward, rx = theta,
    ry = 0). ``speed`` must be in the unit the variant's data gives (the authors feed km/h).
    """

    def __init__(
        self,
        control_dim: int = 3,
        turn_sign: float = TURN_SIGN_PAPER,
        batch: int = 1,
        turn_gains: Tuple[float, float, float] = TURN_GAINS,
        speed_gains: Tuple[float, float, float] = SPEED_GAINS,
        window: int = PID_WINDOW,
        err_angle_mul: float = ERR_ANGLE_MUL,
        des_speed_mul: float = DES_SPEED_MUL,
        max_throttle: float = MAX_THROTTLE,
    ) -> None:
        super().__init__()
        if control_dim not in (3, 4):
            raise ValueError(
                f"PIDController: control_dim must be 3 (x, y, theta) or 4 (lx, ly, rx, ry), got {control_dim}"
            )
        if turn_sign not in (-1.0, 1.0):
            raise ValueError(
                f"PIDController: turn_sign must be -1.0 (paper) or +1.0 (authors), got {turn_sign}"
            )
        self.control_dim: int = int(control_dim)
        self.turn_sign: float = float(turn_sign)
        self.err_angle_mul: float = float(err_angle_mul)
        self.des_speed_mul: float = float(des_speed_mul)
        self.max_throttle: float = float(max_throttle)
        self.turn = PID(*turn_gains, window=window, batch=batch)
        self.speed = PID(*speed_gains, window=window, batch=batch)

    @torch.jit.export
    def reset(self, mask: Optional[Tensor] = None) -> None:
        self.turn.reset(mask)
        self.speed.reset(mask)

    @torch.jit.export
    def resize(self, batch: int) -> None:
        self.turn.resize(batch)
        self.speed.resize(batch)

    @torch.jit.export
    def terms(self, waypoints: Tensor, speed: Tensor) -> Dict[str, Tensor]:
        """One step, with its intermediate values: u, turn, forward, angle_deg, desired_speed."""
        if waypoints.dim() != 3 or waypoints.shape[1] < 2 or waypoints.shape[2] != 2:
            raise ValueError(
                "PIDController: waypoints must be B x N x 2 with N >= 2, got " + str(list(waypoints.shape))
            )
        v = speed.reshape(-1) if speed.dim() == 2 and speed.shape[1] == 1 else speed
        if v.dim() != 1 or v.shape[0] != waypoints.shape[0]:
            raise ValueError(
                "PIDController: speed must be B or B x 1 with B = "
                + str(waypoints.shape[0])
                + ", got "
                + str(list(speed.shape))
            )
        w1 = waypoints[:, 0]
        w2 = waypoints[:, 1]
        aim = (w1 + w2) / 2.0
        angle_deg = torch.clamp(torch.atan2(aim[:, 1], aim[:, 0]), 0.0, math.pi) * (180.0 / math.pi)
        turn = torch.clamp(self.turn((angle_deg - 90.0) * self.err_angle_mul), -1.0, 1.0)
        desired = self.des_speed_mul * torch.linalg.vector_norm(w2 - w1, dim=1)
        forward = torch.clamp(self.speed(desired - v.to(desired.dtype)), 0.0, self.max_throttle)
        zeros = torch.zeros_like(forward)
        channels = [zeros, forward, self.turn_sign * turn]
        if self.control_dim == 4:
            channels.append(zeros)
        u = torch.stack(channels, dim=1)
        return {"u": u, "turn": turn, "forward": forward, "angle_deg": angle_deg, "desired_speed": desired}

    def forward(self, waypoints: Tensor, speed: Tensor) -> Tensor:
        """One step: waypoints B x N x 2 (local frame), measured speed B -> u_PID B x C."""
        return self.terms(waypoints, speed)["u"]

    @torch.jit.export
    def step(self, waypoints: Tensor, speed: Tensor) -> Tensor:
        """Alias of forward."""
        return self.forward(waypoints, speed)


def pid_constants(pid: PIDController) -> Dict[str, object]:
    """The PID's constants as the manifest records them (and the runtime checks them against its own)."""
    return {
        "turn_gains": [pid.turn.kp, pid.turn.ki, pid.turn.kd],
        "speed_gains": [pid.speed.kp, pid.speed.ki, pid.speed.kd],
        "window": pid.turn.n,
        "err_angle_mul": pid.err_angle_mul,
        "des_speed_mul": pid.des_speed_mul,
        "max_throttle": pid.max_throttle,
        "turn_sign": pid.turn_sign,
    }


class Blender(nn.Module):
    """Combine u_MLP and u_PID (both B x C, same channel layout) into u; returns (u, branch).

    Channels: 0 = x / lx (lateral), 1 = y / ly (forward), 2 = theta / rx (yaw), 3 = ry.
    ``w_pid_lat`` weights the PID in the steering/lateral group, ``w_pid_lon`` in the forward
    channel; the MLP gets 1 - w. Defaults 0.5 / 0.5 (rb15 fixed weights; xr14 with lws = [1,1,1]);
    :func:`blend_weights_from_loss_weights` gives the xr14 formula.

    - ``"paper"`` (eq. "blend"): active = ||u|| >= eps (Euclidean over all C channels). Both ->
      u_c = (1 - w_c) u_MLP,c + w_c u_PID,c: the 2 x 2 beta matrix read as row 0 (beta00 = 1 - w_lat,
      beta10 = w_lat) for the lateral group (x, theta, ry: the u_lat pathway of Psi) and row 1
      (beta01 = 1 - w_lon, beta11 = w_lon) for the forward channel y (u_lon). Only MLP -> u_MLP; only
      PID -> u_PID; neither -> 0. No clipping.
    - ``"authors"`` (rb15 ``mlp_pid_control`` = xr14 ``one_of``): MLP x and yaw clipped
      to [-1, 1], MLP forward to [0, 1]; a throttle is active when its
      forward >= eps. Both active: yaw = the PID's if only |PID yaw| >= eps, the MLP's if only
      |MLP yaw| >= eps, else the weighted sum; forward = weighted sum. Only PID: PID yaw and
      forward. Only MLP: MLP yaw and forward. Neither: yaw = forward = 0. Lateral x comes from the
      (clipped) MLP in every branch; ry (C = 4, which rb15 has no counterpart for) is the MLP's, unclipped.
    - ``"pid_only"`` (AIM-MT): u = u_PID, zeroed when its forward < eps (branch NONE or PID).
    - ``"mlp_only"`` (Huang et al.): u = u_MLP (branch MLP).
    """

    def __init__(
        self,
        policy: str = "paper",
        eps: float = MIN_ACT_THRT,
        w_pid_lat: float = BLEND_WEIGHT_PID,
        w_pid_lon: float = BLEND_WEIGHT_PID,
    ) -> None:
        super().__init__()
        if policy not in POLICIES:
            raise ValueError(f"Blender: policy must be one of {POLICIES}, got {policy!r}")
        for name, w in (("w_pid_lat", w_pid_lat), ("w_pid_lon", w_pid_lon)):
            if not 0.0 <= w <= 1.0:
                raise ValueError(f"Blender: {name} must lie in [0, 1], got {w}")
        if not eps > 0:
            raise ValueError(f"Blender: eps must be > 0, got {eps}")
        self.policy: str = policy
        self.eps: float = float(eps)
        self.w_pid_lat: float = float(w_pid_lat)
        self.w_pid_lon: float = float(w_pid_lon)

    def _pid_weights(self, like: Tensor) -> Tensor:
        w = torch.full((like.shape[1],), self.w_pid_lat, dtype=like.dtype, device=like.device)
        w[1] = self.w_pid_lon
        return w

    def _paper(self, u_mlp: Tensor, u_pid: Tensor) -> Tuple[Tensor, Tensor]:
        mlp_on = torch.linalg.vector_norm(u_mlp, dim=1) >= self.eps
        pid_on = torch.linalg.vector_norm(u_pid, dim=1) >= self.eps
        w = self._pid_weights(u_mlp)
        blended = (1.0 - w) * u_mlp + w * u_pid
        both = (mlp_on & pid_on).unsqueeze(1)
        u = torch.where(
            both,
            blended,
            torch.where(
                mlp_on.unsqueeze(1), u_mlp, torch.where(pid_on.unsqueeze(1), u_pid, torch.zeros_like(u_mlp))
            ),
        )
        return u, _branch(mlp_on, pid_on)

    def _authors(self, u_mlp: Tensor, u_pid: Tensor) -> Tuple[Tensor, Tensor]:
        # rb15 clips the MLP's x as it does its yaw: the ReLU head's 2u - 1 is unbounded above.
        mlp_x = torch.clamp(u_mlp[:, 0], -1.0, 1.0)
        mlp_yaw = torch.clamp(u_mlp[:, 2], -1.0, 1.0)
        mlp_fwd = torch.clamp(u_mlp[:, 1], 0.0, 1.0)
        pid_yaw = u_pid[:, 2]
        pid_fwd = u_pid[:, 1]
        mlp_on = mlp_fwd >= self.eps
        pid_on = pid_fwd >= self.eps
        pid_steers = pid_yaw.abs() >= self.eps
        mlp_steers = mlp_yaw.abs() >= self.eps
        mixed_yaw = self.w_pid_lat * pid_yaw + (1.0 - self.w_pid_lat) * mlp_yaw
        both_yaw = torch.where(
            pid_steers & ~mlp_steers, pid_yaw, torch.where(mlp_steers & ~pid_steers, mlp_yaw, mixed_yaw)
        )
        both_fwd = self.w_pid_lon * pid_fwd + (1.0 - self.w_pid_lon) * mlp_fwd
        zero = torch.zeros_like(mlp_yaw)
        both = mlp_on & pid_on
        yaw = torch.where(both, both_yaw, torch.where(pid_on, pid_yaw, torch.where(mlp_on, mlp_yaw, zero)))
        fwd = torch.where(both, both_fwd, torch.where(pid_on, pid_fwd, torch.where(mlp_on, mlp_fwd, zero)))
        channels = [mlp_x, fwd, yaw]
        if u_mlp.shape[1] == 4:
            channels.append(u_mlp[:, 3])
        return torch.stack(channels, dim=1), _branch(mlp_on, pid_on)

    def _pid_only(self, u_pid: Tensor) -> Tuple[Tensor, Tensor]:
        pid_on = u_pid[:, 1] >= self.eps
        u = torch.where(pid_on.unsqueeze(1), u_pid, torch.zeros_like(u_pid))
        return u, _branch(torch.zeros_like(pid_on), pid_on)

    def forward(self, u_mlp: Optional[Tensor], u_pid: Optional[Tensor]) -> Tuple[Tensor, Tensor]:
        """Blend one step: u_MLP and u_PID of shape B x C (C = 3 or 4) -> (u B x C, branch B int64)."""
        if self.policy == "mlp_only":
            if u_mlp is None:
                raise ValueError("Blender(mlp_only): u_mlp is required")
            _check_control("u_mlp", u_mlp)
            ones = torch.ones(u_mlp.shape[0], dtype=torch.bool, device=u_mlp.device)
            return u_mlp, _branch(ones, ~ones)
        if u_pid is None:
            raise ValueError("Blender(" + self.policy + "): u_pid is required")
        _check_control("u_pid", u_pid)
        if self.policy == "pid_only":
            return self._pid_only(u_pid)
        if u_mlp is None:
            raise ValueError("Blender(" + self.policy + "): u_mlp is required (use policy='pid_only')")
        _check_control("u_mlp", u_mlp)
        if u_mlp.shape != u_pid.shape:
            raise ValueError(
                "Blender: u_mlp and u_pid must have the same shape, got "
                + str(list(u_mlp.shape))
                + " and "
                + str(list(u_pid.shape))
            )
        u_pid = u_pid.to(u_mlp.dtype)
        if self.policy == "paper":
            return self._paper(u_mlp, u_pid)
        return self._authors(u_mlp, u_pid)


def _check_control(name: str, u: Tensor) -> None:
    if u.dim() != 2 or (u.shape[1] != 3 and u.shape[1] != 4):
        raise ValueError(
            "Blender: "
            + name
            + " must be B x 3 (x, y, theta) or B x 4 (lx, ly, rx, ry), got "
            + str(list(u.shape))
        )


def _branch(mlp_on: Tensor, pid_on: Tensor) -> Tensor:
    # BRANCH_MLP * mlp_on + BRANCH_PID * pid_on, written out: TorchScript cannot read module globals.
    return mlp_on.to(torch.long) * 2 + pid_on.to(torch.long)


class ControlPolicy(nn.Module):
    """PID controller + blender for one model family, stateful across frames.

    ``variant``: ``"paper"`` (turn_sign -1, paper blend) or ``"authors"`` (turn_sign +1, rb15 blend).
    ``controller``: ``"blend"`` (Seq-DeepIPC / DeepIPC), ``"pid_only"`` (AIM-MT, no MLP) or
    ``"mlp_only"`` (Huang et al., no waypoints). ``turn_sign`` and ``policy`` may be overridden.
    """

    def __init__(
        self,
        variant: str = "paper",
        control_dim: int = 3,
        controller: str = "blend",
        batch: int = 1,
        eps: float = MIN_ACT_THRT,
        w_pid_lat: float = BLEND_WEIGHT_PID,
        w_pid_lon: float = BLEND_WEIGHT_PID,
        turn_sign: Optional[float] = None,
        policy: Optional[str] = None,
    ) -> None:
        super().__init__()
        if variant not in ("paper", "authors"):
            raise ValueError(f"ControlPolicy: variant must be 'paper' or 'authors', got {variant!r}")
        if controller not in ("blend", "pid_only", "mlp_only"):
            raise ValueError(
                f"ControlPolicy: controller must be 'blend', 'pid_only' or 'mlp_only', got {controller!r}"
            )
        if turn_sign is None:
            turn_sign = TURN_SIGN_PAPER if variant == "paper" else TURN_SIGN_AUTHORS
        if policy is None:
            policy = variant if controller == "blend" else controller
        self.uses_pid: bool = policy != "mlp_only"
        self.control_dim: int = int(control_dim)
        self.pid = PIDController(control_dim=control_dim, turn_sign=turn_sign, batch=batch)
        self.blender = Blender(policy=policy, eps=eps, w_pid_lat=w_pid_lat, w_pid_lon=w_pid_lon)

    @torch.jit.export
    def reset(self, mask: Optional[Tensor] = None) -> None:
        """Clear the PID state (call at the start of every route)."""
        self.pid.reset(mask)

    @torch.jit.export
    def resize(self, batch: int) -> None:
        self.pid.resize(batch)

    def forward(
        self, waypoints: Optional[Tensor], mlp_control: Optional[Tensor], speed: Optional[Tensor]
    ) -> Tuple[Tensor, Dict[str, Tensor]]:
        """One frame: waypoints B x N x 2, MLP control B x C (or None), speed B -> (u, diagnostics).

        diagnostics: ``branch`` always; ``u_pid``, ``turn``, ``forward``, ``angle_deg``,
        ``desired_speed`` when the PID runs; ``u_mlp`` when given.
        """
        diag: Dict[str, Tensor] = {}
        u_pid: Optional[Tensor] = None
        if self.uses_pid:
            if waypoints is None or speed is None:
                raise ValueError("ControlPolicy: waypoints and speed are required by the PID")
            terms = self.pid.terms(waypoints, speed)
            u_pid = terms["u"]
            diag["u_pid"] = u_pid
            for k in ("turn", "forward", "angle_deg", "desired_speed"):
                diag[k] = terms[k]
        if mlp_control is not None:
            diag["u_mlp"] = mlp_control
        u, branch = self.blender(mlp_control, u_pid)
        diag["branch"] = branch
        return u, diag

    @torch.jit.export
    def step(
        self, waypoints: Optional[Tensor], mlp_control: Optional[Tensor], speed: Optional[Tensor]
    ) -> Tuple[Tensor, Dict[str, Tensor]]:
        """Alias of forward."""
        return self.forward(waypoints, mlp_control, speed)
