"""Bird's-eye-view (BEV) projection of a per-pixel segmentation, and EMA fusion of BEV sequences.

Each pixel carries a point ``(x lateral, right +; z forward)`` in metres (the batch's ``points``
channels 0 and 1) and a class (argmax of the segmentation scores). The point is splatted into a
``rows x cols`` grid, one channel per class, so a cell is 1 in every class channel that has at least
one point in it (the authors' one-hot-per-cell occupancy, the paper's ``Agg`` of eq. ``bev_agg``).
Row 0 is the FARTHEST row; columns grow to the right; the robot sits at the bottom centre.

Grids (``grid=``):

``"paper"`` (eq. ``bev_index``): forward ``(0, F]``, lateral ``[-L, L]`` (16 m / 16 m at 128 x 256,
    0.125 m cells), floor indexing ``i = floor(fwd / dx)``, ``j = floor((lat + L) / dy)``,
    ``row = rows - 1 - i``. The paper calls forward ``x`` and left-right ``y``; its ``y + 16`` only puts
    column 0 on the left of the image when ``y`` is lateral **right-positive**, so ``y`` is our
    ``points[:, 0]`` as is (right = high columns, as in the authors' grid). The domain is closed at the
    far and side edges, where floor gives ``i = rows`` / ``j = cols``: those edge points (forward exactly
    ``F``, lateral exactly ``+L``) go to the last row / column instead of being lost. Forward ``<= 0``
    is outside.
``"authors"`` (rb15 ``gen_top_view_sc_ptcloud``): ``col = round((lat + L)(W - 1) / 2L)``,
    ``row = round(fwd (1 - H) / F + (H - 1))`` with ``torch.round`` (half to even), kept when
    ``0 <= col <= W-1`` and ``0 <= row <= H-1``; defaults L = 8 m, F = 16 m at 128 x 256.
``"xr14"``: the same formulas with A = 24 m (lateral +-24, forward 0..24) at 256 x 512 (DeepIPC).

Non-finite points (NaN, +-inf) are dropped in every grid. The authors' loader maps NaN to 0 before
the projection (which piles invalid pixels into the ego cell); that quirk belongs to the data module,
and with its zeros the pile-up happens here by itself.

The projection is not differentiable (argmax + index writes), as in the authors' code.
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor, nn

# grid name -> (rows, cols, forward_m, lateral_m) used for arguments left as None
GRID_PRESETS = {
    "paper": (128, 256, 16.0, 16.0),
    "authors": (128, 256, 16.0, 8.0),
    "xr14": (256, 512, 24.0, 24.0),
}


class BevProjector(nn.Module):
    """Splat a batch of segmented point clouds into BEV class-occupancy maps.

    Args:
        grid: ``"paper"``, ``"authors"`` or ``"xr14"`` (see the module docstring).
        n_classes: number of class channels C (the segmentation's channel count).
        rows, cols: BEV size; ``None`` takes the grid's preset (paper/authors 128 x 256, xr14 256 x 512).
        forward_m: forward extent F in metres (preset: paper 16, authors 16, xr14 24).
        lateral_m: half lateral extent L in metres (preset: paper 16, authors 8, xr14 24).
    """

    def __init__(
        self,
        grid: str = "paper",
        n_classes: int = 20,
        rows: Optional[int] = None,
        cols: Optional[int] = None,
        forward_m: Optional[float] = None,
        lateral_m: Optional[float] = None,
    ) -> None:
        super().__init__()
        if grid not in GRID_PRESETS:
            raise ValueError(f"BevProjector: grid must be one of {sorted(GRID_PRESETS)}, got {grid!r}")
        p_rows, p_cols, p_fwd, p_lat = GRID_PRESETS[grid]
        self.grid = grid
        self.n_classes = int(n_classes)
        self.rows = int(p_rows if rows is None else rows)
        self.cols = int(p_cols if cols is None else cols)
        self.forward_m = float(p_fwd if forward_m is None else forward_m)
        self.lateral_m = float(p_lat if lateral_m is None else lateral_m)
        # "xr14" is the authors' formula family; only the preset differs
        self.round_to_nearest = grid != "paper"
        if self.n_classes < 1 or self.rows < 1 or self.cols < 1:
            raise ValueError(
                f"BevProjector: n_classes, rows and cols must be >= 1, got "
                f"{self.n_classes}, {self.rows}, {self.cols}"
            )
        if self.round_to_nearest and (self.rows < 2 or self.cols < 2):
            raise ValueError(f"BevProjector: grid {grid!r} needs rows >= 2 and cols >= 2")
        if self.forward_m <= 0.0 or self.lateral_m <= 0.0:
            raise ValueError(
                f"BevProjector: forward_m and lateral_m must be > 0, got {self.forward_m}, {self.lateral_m}"
            )

    def extra_repr(self) -> str:
        return (
            f"grid={self.grid!r}, n_classes={self.n_classes}, rows={self.rows}, cols={self.cols}, "
            f"forward_m={self.forward_m}, lateral_m={self.lateral_m}"
        )

    def cell_indices(self, lateral: Tensor, forward: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Row, column (int64) and validity mask of points given as lateral/forward tensors (metres)."""
        finite = torch.isfinite(lateral) & torch.isfinite(forward)
        # zero the non-finite values so the integer casts below stay defined; they are masked anyway
        lat = torch.where(finite, lateral, torch.zeros_like(lateral))
        fwd = torch.where(finite, forward, torch.zeros_like(forward))
        if self.round_to_nearest:
            # authors' formula, same operation order (matters for half-to-even ties)
            col_f = torch.round((lat + self.lateral_m) * (self.cols - 1) / (2.0 * self.lateral_m))
            row_f = torch.round(fwd * (1 - self.rows) / self.forward_m + (self.rows - 1))
            valid = finite & (col_f >= 0) & (col_f <= self.cols - 1) & (row_f >= 0) & (row_f <= self.rows - 1)
            row = row_f.to(torch.int64)
            col = col_f.to(torch.int64)
        else:
            dx = self.forward_m / self.rows
            dy = 2.0 * self.lateral_m / self.cols
            valid = (
                finite
                & (fwd > 0)
                & (fwd <= self.forward_m)
                & (lat >= -self.lateral_m)
                & (lat <= self.lateral_m)
            )
            # closed far/side edges: floor gives rows / cols there, which belongs to the last cell
            i = torch.clamp(torch.floor(fwd / dx), 0, self.rows - 1).to(torch.int64)
            col = torch.clamp(torch.floor((lat + self.lateral_m) / dy), 0, self.cols - 1).to(torch.int64)
            row = self.rows - 1 - i
        return row, col, valid

    def forward(self, seg: Tensor, points: Tensor) -> Tensor:
        """Project one frame per sample.

        Args:
            seg: B x C x H x W class scores (C = n_classes); the class of a pixel is the argmax over C.
            points: B x 2 x H x W, channel 0 lateral (right +), channel 1 forward, metres.

        Returns:
            B x C x rows x cols occupancy (1 where a point of that class fell into the cell), no grad,
            dtype of ``seg`` when floating point, else float32.
        """
        if seg.dim() != 4 or points.dim() != 4:
            raise ValueError(
                "BevProjector.forward: seg must be B x C x H x W and points B x 2 x H x W, got "
                + str(list(seg.shape))
                + " and "
                + str(list(points.shape))
            )
        b, c, h, w = seg.shape[0], seg.shape[1], seg.shape[2], seg.shape[3]
        if c != self.n_classes:
            raise ValueError(
                "BevProjector.forward: seg has "
                + str(c)
                + " channels, expected n_classes="
                + str(self.n_classes)
            )
        if points.shape[0] != b or points.shape[1] != 2 or points.shape[2] != h or points.shape[3] != w:
            raise ValueError(
                "BevProjector.forward: points must be B x 2 x H x W = "
                + str([b, 2, h, w])
                + ", got "
                + str(list(points.shape))
            )
        seg = seg.detach()
        points = points.detach()
        out_dtype = seg.dtype if seg.is_floating_point() else torch.float32
        label = seg.max(dim=1).indices  # B x H x W; same indices as argmax, several times faster on CPU
        row, col, valid = self.cell_indices(points[:, 0], points[:, 1])
        sample = torch.arange(b, device=seg.device).view(b, 1, 1)
        cells = self.rows * self.cols
        flat = ((sample * self.n_classes + label) * self.rows + row) * self.cols + col
        n_out = b * self.n_classes * cells
        # invalid points are written to one spare slot past the end, dropped afterwards (static shapes)
        flat = torch.where(valid, flat, torch.full_like(flat, n_out)).reshape(-1)
        out = torch.zeros(n_out + 1, dtype=out_dtype, device=seg.device)
        out.scatter_(0, flat, torch.ones(flat.shape, dtype=out_dtype, device=seg.device))
        return out[:n_out].view(b, self.n_classes, self.rows, self.cols)


def ema_fuse(bevs: Tensor, alpha: float) -> Tensor:
    """Exponential smoothing of a BEV sequence (paper eq. ``bev_ema``), oldest frame first.

    ``M~_1 = M_1`` and ``M~_k = alpha * M_k + (1 - alpha) * M~_{k-1}``; returns ``M~_K``.

    Args:
        bevs: B x K x C x Hb x Wb, frame K is the current one.
        alpha: smoothing factor in (0, 1]; 1 keeps only the current frame.
    """
    if bevs.dim() != 5:
        raise ValueError("ema_fuse: bevs must be B x K x C x Hb x Wb, got " + str(list(bevs.shape)))
    if not (alpha > 0.0 and alpha <= 1.0):
        raise ValueError("ema_fuse: alpha must be in (0, 1], got " + str(alpha))
    fused = bevs[:, 0]
    for k in range(1, bevs.shape[1]):
        fused = alpha * bevs[:, k] + (1.0 - alpha) * fused
    return fused
