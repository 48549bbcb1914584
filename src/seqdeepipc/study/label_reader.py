"""What a network reading a *perfect* segmentation learns to drive at a given budget.

``python -m seqdeepipc.study.label_reader [view=bev|image|none] [coords=true] [steps=1000] [batch=5]
[seeds=0,1] [TRAINING OVERRIDE ...]`` trains ``LabelReader`` from scratch on the current frame's labelled
classes (grouped into ``GROUPS``), either as the image shows them (``view=image``) or splatted into the
models' BEV (``view=bev``, the paper grid at the input size, what DeepIPC's BEV encoder reads), with the
route inputs, and scores it on the test windows with the networks' metrics. ``view=none`` is the same
net without the map (a blind network under the same budget); ``coords=true`` adds two coordinate channels
(x, y in [-1, 1]) to the map, so that the pooled features can say *where* things are.

It answers the question the learning check leaves open: when a camera model's driving heads stay at
the no-camera trees, is it perception that fails, or the reading of the scene at that budget? The reader
gets perception for free (the labels, not a prediction of them) and spends the whole budget on driving.
Windows are the training config's (``profile=quick``, K = 1), the learning check's; the batches are
drawn at random from every training window (``steps`` x ``batch``), AdamW at ``lr``, L1 on the
waypoints plus L1 on the control.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from seqdeepipc.config import hydra_main
from seqdeepipc.errors import InputError
from seqdeepipc.labels import CLASS_NAMES, N_CLASSES
from seqdeepipc.training.baselines import BLIND_TASKS, N_COMMANDS

# channel -> the classes it marks: the walkway kinds (the worn path across grass is labelled sidewalk),
# what stands on it ("none" is a walkway bin, which has no Cityscapes class), the rest
_GROUP_NAMES = {
    "road": ("road",),
    "sidewalk": ("sidewalk",),
    "terrain": ("terrain",),
    "obstacle": (
        "none",
        "fence",
        "pole",
        "person",
        "rider",
        "car",
        "truck",
        "bus",
        "train",
        "motorcycle",
        "bicycle",
    ),
    "scenery": ("building", "wall", "traffic light", "traffic sign", "vegetation", "sky"),
}
GROUPS = {g: tuple(CLASS_NAMES.index(n) for n in names) for g, names in _GROUP_NAMES.items()}
VIEWS = ("bev", "image", "none")
WIDTHS = (32, 32, 64, 64, 64)  # one stride-2 3x3 conv per width: H / 32 x W / 32 at the end
HIDDEN = 256
ROUTE_POINT_SCALE = 10.0  # metres per input unit (the nets' route_point_scale fix, docs/variants.md)


class LabelReader(nn.Module):
    """Conv stack on the class map (+ coordinates) -> global average pool -> MLP with the route inputs
    (route points / ROUTE_POINT_SCALE, speed, one-hot command) -> waypoints (N x 2) and control (C).
    ``map_channels=0``: no conv stack (the blind network)."""

    def __init__(self, map_channels: int, n_waypoints: int, control_dim: int, coords: bool = False) -> None:
        super().__init__()
        self.coords = bool(coords) and map_channels > 0
        self.n_waypoints, self.control_dim = int(n_waypoints), int(control_dim)
        layers: list[nn.Module] = []
        c_in = map_channels + (2 if self.coords else 0)
        for width in WIDTHS if map_channels else ():
            layers += [nn.Conv2d(c_in, width, 3, stride=2, padding=1), nn.BatchNorm2d(width), nn.ReLU()]
            c_in = width
        self.encoder = nn.Sequential(*layers)
        features = WIDTHS[-1] if map_channels else 0
        self.head = nn.Sequential(
            nn.Linear(features + 4 + 1 + N_COMMANDS, HIDDEN),
            nn.ReLU(),
            nn.Linear(HIDDEN, HIDDEN),
            nn.ReLU(),
            nn.Linear(HIDDEN, 2 * self.n_waypoints + self.control_dim),
        )

    def forward(
        self, maps: Tensor, route_points: Tensor, speed: Tensor, command: Tensor
    ) -> dict[str, Tensor]:
        inputs = [
            route_points.reshape(len(route_points), -1) / ROUTE_POINT_SCALE,
            speed.reshape(len(route_points), -1),
            F.one_hot(command.long().reshape(-1), N_COMMANDS).to(route_points.dtype),
        ]
        if len(self.encoder):
            x = maps.to(route_points.dtype)
            if self.coords:
                b, _, h, w = x.shape
                ys = torch.linspace(-1.0, 1.0, h, dtype=x.dtype).view(1, 1, h, 1).expand(b, 1, h, w)
                xs = torch.linspace(-1.0, 1.0, w, dtype=x.dtype).view(1, 1, 1, w).expand(b, 1, h, w)
                x = torch.cat([x, xs, ys], 1)
            inputs.insert(0, self.encoder(x).mean((2, 3)))
        y = self.head(torch.cat(inputs, 1))
        return {
            "waypoints": y[:, : 2 * self.n_waypoints].reshape(-1, self.n_waypoints, 2),
            "control": y[:, 2 * self.n_waypoints :],
        }


def group_maps(seg: Tensor, points: Tensor, view: str, projector=None) -> Tensor:
    """The labelled current frame (``seg``: B x H x W class ids; ``points``: B x 2+ x H x W) as a
    B x len(GROUPS) x H x W uint8 occupancy, in the image or (``view="bev"``, ``projector`` a
    ``BevProjector``) in its BEV."""
    from seqdeepipc.training.losses import one_hot_frames

    one_hot = one_hot_frames(seg, N_CLASSES)
    if view == "bev":
        one_hot = projector(one_hot, points.float())
    return torch.stack([one_hot[:, list(ids)].amax(1) for ids in GROUPS.values()], 1).to(torch.uint8)


def collect(loader, view: str, projector=None, desc: str = "") -> dict[str, Tensor]:
    """Every window of ``loader``: the current frame's ``group_maps`` (none for ``view="none"``), the
    route inputs and the targets, stacked."""
    keys = ("route_points", "speed", "command", "waypoints", "control")
    rows: dict[str, list[Tensor]] = {k: [] for k in ("maps", *keys)}
    for batch in tqdm(loader, desc=desc, unit="batch"):
        if view != "none":
            rows["maps"].append(group_maps(batch["seg"][:, -1], batch["points"][:, -1], view, projector))
        for k in keys:
            rows[k].append(batch[k].float() if k != "command" else batch[k].long())
    out = {k: torch.cat(v) for k, v in rows.items() if v}
    if view == "none":
        out["maps"] = torch.zeros(len(out["speed"]), 0, 1, 1, dtype=torch.uint8)
    return out


def train_reader(
    data: dict[str, Tensor], *, coords: bool, steps: int, batch: int, lr: float, seed: int
) -> LabelReader:
    """``steps`` AdamW steps on batches of ``batch`` windows drawn at random from ``data``."""
    torch.manual_seed(seed)
    net = LabelReader(
        data["maps"].shape[1], data["waypoints"].shape[1], data["control"].shape[1], coords=coords
    )
    opt = torch.optim.AdamW(net.parameters(), lr=lr)
    draw = torch.Generator().manual_seed(seed)
    n = len(data["speed"])
    for _ in tqdm(range(steps), desc=f"label reader: seed {seed}", unit="step", leave=False):
        i = torch.randint(0, n, (batch,), generator=draw)
        out = net(data["maps"][i], data["route_points"][i], data["speed"][i], data["command"][i])
        loss = F.l1_loss(out["waypoints"], data["waypoints"][i]) + F.l1_loss(
            out["control"], data["control"][i]
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net.eval()


@torch.no_grad()
def score(net: LabelReader, data: dict[str, Tensor], chunk: int = 256) -> dict[str, float]:
    """Test wp_mae / ctrl_mae of ``net`` on ``data`` with the networks' metrics."""
    from seqdeepipc.training.metrics import MetricSet

    metrics = MetricSet(BLIND_TASKS)
    for a in range(0, len(data["speed"]), chunk):
        part = {k: v[a : a + chunk] for k, v in data.items()}
        metrics.update(net(part["maps"], part["route_points"], part["speed"], part["command"]), part)
    return {f"test/{k}": float(v) for k, v in metrics.compute().items()}


def run(
    overrides: list[str], view: str, coords: bool, steps: int, batch: int, lr: float, seeds: list[int]
) -> list[dict[str, float]]:
    """Each seed's test scores of a reader trained on the training windows of ``overrides``' data."""
    from hydra.utils import instantiate

    from seqdeepipc.config import compose_train
    from seqdeepipc.nets.bev import BevProjector

    if view not in VIEWS:
        raise InputError(f"label reader: view={view}: expected one of {', '.join(VIEWS)}")
    if steps < 1 or batch < 1:
        raise InputError(f"label reader: steps={steps} batch={batch}: both must be >= 1")
    cfg = compose_train(["seq=1", "profile=quick", *overrides])
    h, w = (int(v) for v in cfg.data.input_size)
    projector = BevProjector(grid="paper", n_classes=N_CLASSES, rows=h, cols=w)
    dm = instantiate(cfg.data)
    dm.setup("fit")
    train = collect(dm.train_dataloader(), view, projector, "label reader: training windows")
    dm.setup("test")
    test = collect(dm.test_dataloader(), view, projector, "label reader: test windows")
    return [
        score(train_reader(train, coords=coords, steps=steps, batch=batch, lr=lr, seed=s), test)
        for s in seeds
    ]


@dataclass
class ReaderConfig:
    PASSTHROUGH: ClassVar[str] = "train"  # every other key=value argument: an override of the training config
    train: list[str] = field(default_factory=list)  # overrides of seq=1 profile=quick (data.root=..., ...)
    view: str = "bev"  # bev | image | none (VIEWS)
    coords: bool = False  # add x, y coordinate channels to the map
    steps: int = 1000  # the learning check's: 20 epochs x 50 batches
    batch: int = 5
    lr: float = 1.0e-3  # the quick profile's
    seeds: list[int] = field(default_factory=lambda: [0])


@hydra_main("study.label_reader", schema=ReaderConfig)
def main(cfg: ReaderConfig) -> None:
    seeds = [int(s) for s in cfg.seeds]
    scores = run(
        list(cfg.train), cfg.view, bool(cfg.coords), int(cfg.steps), int(cfg.batch), float(cfg.lr), seeds
    )
    name = f"view={cfg.view} coords={str(cfg.coords).lower()} steps={cfg.steps} batch={cfg.batch}"
    print("| reader | seed | wp_mae | ctrl_mae |\n|---|---:|---:|---:|")
    for seed, s in zip(seeds, scores):
        print(f"| {name} | {seed} | {s['test/wp_mae']:.4f} | {s['test/ctrl_mae']:.4f} |")
    if len(scores) > 1:
        mean = {m: sum(s[f"test/{m}"] for s in scores) / len(scores) for m in ("wp_mae", "ctrl_mae")}
        print(f"| {name} | mean | {mean['wp_mae']:.4f} | {mean['ctrl_mae']:.4f} |")


if __name__ == "__main__":
    main()
