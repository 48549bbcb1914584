"""A blind policy: Seq-DeepIPC's planning and control with no camera input (what the camera is worth).

The planner and the heads are Seq-DeepIPC's (``nets/deepipc.py``'s modules, imported, not copied):
GRUCell(7, 192) over ``[xy, rp1, rp2, speed]`` with Linear(192 -> 2) for 5 waypoints, and 3 command heads
Linear(192 -> C) + ReLU (or sigmoid) with the de-normalisation ``u0*2-1, u1, u2*2-1``. Seq-DeepIPC's GRU
starts from the fused RGB / BEV features; here it starts from a learnt function of what a blind policy
has, ``h0 = initial_state(cat[rp1, rp2, speed, one_hot(command)])``: Linear(4 + S + 3 -> 192) -> ReLU ->
Linear(192 -> 192), no activation at the end (as the fusion's last Linear). Two layers, not one: with one
Linear, h0 would be affine in the inputs, and the command could only shift it. ``route_point_scale``
divides the route points as Seq-DeepIPC's switch does, wherever they enter (h0 and the GRU), so a camera
gain compares nets that read the route points alike.

It reads no frame: ``encode_frame`` returns nothing and ``decide`` ignores the K frames (any K, none
included), so ``seq=K`` trains it unchanged (the data still loads K frames a window; the net never
reads them), and ``forward`` needs no ``rgb``.
"""

from __future__ import annotations

from typing import Dict, List

import torch
from torch import Tensor, nn

from seqdeepipc.nets.base import DrivingNet
from seqdeepipc.nets.blocks import (
    WaypointPlanner,
    check_choice,
    check_control_dim,
    check_route_point_scale,
    joystick_denorm,
)
from seqdeepipc.nets.deepipc import CONTROL_ACTIVATIONS, command_heads
from seqdeepipc.nets.registry import register_model

HIDDEN_SIZE = 192  # Seq-DeepIPC's GRU hidden size


class Blind(DrivingNet):
    """GRU planner and command heads whose initial state is an MLP of the route points, speed and command.

    Args:
        control_dim: C of the control heads (3 or 4).
        n_commands: command heads, and the size of the command's one-hot.
        n_waypoints: GRU rollout steps.
        control_activation: the heads' output activation (``nets.deepipc.CONTROL_ACTIVATIONS``).
        route_point_scale: metres per input unit of the route points (1 = none).
    """

    def __init__(
        self,
        *,
        control_dim: int,
        n_commands: int,
        n_waypoints: int,
        control_activation: str,
        route_point_scale: float = 1.0,
    ) -> None:
        # the MGN parameter of both tasks: the first layer both pass through (as fusion.0 in Seq-DeepIPC)
        mgn = {"waypoints": "initial_state.0.weight", "control": "initial_state.0.weight"}
        inputs = ("route_points", "speed", "command")
        super().__init__("blind", ("waypoints", "control"), inputs, mgn, speed_dim=1)
        self.n_commands = int(n_commands)
        context = 4 + self.speed_dim
        self.initial_state = nn.Sequential(
            nn.Linear(context + self.n_commands, HIDDEN_SIZE),
            nn.ReLU(),
            nn.Linear(HIDDEN_SIZE, HIDDEN_SIZE),
        )
        self.planner = WaypointPlanner(context_size=context, hidden_size=HIDDEN_SIZE, n_waypoints=n_waypoints)
        self.control_heads = command_heads(HIDDEN_SIZE, control_dim, self.n_commands, control_activation)
        self.control_denorm = joystick_denorm(control_dim)
        self.route_point_scale = check_route_point_scale("blind", route_point_scale)

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        """Nothing: the blind policy keeps no per-frame features (the runtime's cache stays empty)."""
        out: Dict[str, Tensor] = {}
        return out

    @torch.jit.export
    def decide(
        self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor
    ) -> Dict[str, Tensor]:
        """Initial state from the route inputs, GRU rollout, the command's head; ``frames`` is not read."""
        b = route_points.shape[0]
        self.check_route_inputs(route_points, speed, b)
        if command.dim() != 1 or command.shape[0] != b:
            raise ValueError(self.name + ": command must be a B = " + str(b) + " vector of ints")
        dtype = route_points.dtype
        rp = route_points / self.route_point_scale
        context = torch.cat([rp[:, 0], rp[:, 1], speed.to(dtype)], dim=1)
        # a comparison, not F.one_hot: an out-of-range command gets zeros here and the heads' clear error
        codes = torch.arange(self.n_commands, device=command.device)
        one_hot = (command.view(-1, 1).to(torch.int64) == codes.view(1, -1)).to(dtype)
        hidden = self.initial_state(torch.cat([context, one_hot], dim=1))
        waypoints, hidden = self.planner(hidden, context)
        control = self.control_denorm(self.control_heads(hidden, command))
        return {"waypoints": waypoints, "control": control}

    def forward(self, batch: Dict[str, Tensor]) -> Dict[str, Tensor]:
        """``batch``: the docs/batch.md schema; reads ``route_points``, ``speed`` and ``command`` only (an
        ``rgb`` of any K may be there: no frame is read, so none is encoded)."""
        route_points = self._check_key(batch, "route_points", [-1, 2, 2], "B x 2 x 2")
        b = route_points.shape[0]
        speed = self._check_key(batch, "speed", [b, self.speed_dim], "B x S")
        command = self._check_key(batch, "command", [b], "B int64")
        frames: List[Dict[str, Tensor]] = []
        return self.decide(frames, route_points, speed, command)


@register_model(display="Blind (no camera)", row=5, cost=0.05, study=False)
def blind(
    *,
    control_dim: int = 3,
    n_commands: int = 3,
    n_waypoints: int = 5,
    control_activation: str = "relu",
    route_point_scale: float = 1.0,
) -> Blind:
    """Build the blind policy (156,683 parameters with control_dim 3; 157,262 with 4).

    Args:
        control_dim: 3 (x, y, theta) or 4 (lx, ly, rx, ry).
        n_commands: command heads (0 straight, 1 left, 2 right).
        n_waypoints: GRU rollout steps.
        control_activation: "relu" (the authors' head: a unit that is off gives -1 and no gradient) or
            "sigmoid" (never dead; same state dict).
        route_point_scale: metres per input unit of the route points (1 = none; 10 as Seq-DeepIPC's switch).
    """
    check_choice("blind", "control_activation", control_activation, CONTROL_ACTIVATIONS)
    check_control_dim("blind", control_dim)
    if n_commands < 1:
        raise ValueError(f"blind: n_commands must be >= 1, got {n_commands}")
    return Blind(
        control_dim=int(control_dim),
        n_commands=int(n_commands),
        n_waypoints=int(n_waypoints),
        control_activation=control_activation,
        route_point_scale=route_point_scale,
    )
