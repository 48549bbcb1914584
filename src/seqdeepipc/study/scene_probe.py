"""Where is the operator's decision: in the route inputs, in the image, in the scene? A ladder of trees.

``python -m seqdeepipc.study.scene_probe [encoder=WEIGHTS] [data.root=...] [TRAINING OVERRIDE ...]`` fits
the learning check's no-camera trees (``training.baselines.BlindTrees``: [rp1, rp2, speed, command]) and
the same trees given more of what the camera shows, then scores each on the test windows. The rungs, from
what a network has to learn to what a perfect perception would give:

- ``encoder=WEIGHTS`` (a ``make pretrain`` file, optional): the frozen encoder's f8 features of the
  current frame, average-pooled as the fusion pools them, reduced to ENCODER_PCA components (fitted on
  the training frames) — what pretrained perception hands the driving heads; and the same f8 features
  kept at every cell of the map (2 x 4 at 64 x 128), reduced the same way — what a fusion that keeps
  position (``fusion_pool=flatten``) would be handed; and the lane ahead as a linear read of those
  cells gives it (ridge regression fitted on the training frames against the lane truth; its test R^2
  is printed): whether the features hold the lane at all, for a reader that looks for it;
- the segmentation: the current frame's labelled classes as fractions of SEG_CELLS image cells (a
  perfect segmenter, read coarsely);
- its BEV: the labelled classes splatted by the models' BEV projector (the paper grid, H x W cells) and
  pooled to BEV_CELLS cells (the map Seq-DeepIPC's BEV encoder reads, from perfect segmentation);
- the walkway's edges, in the image and in its BEV: for each EDGE_CLASSES class, where it starts, ends and
  lies along EDGE_IMAGE_ROWS rows of the labelled image's ground part and along the EDGE_BANDS_M
  distance bands of its BEV (``edge_features``), at full resolution: what an ideal reader of a perfect
  segmentation could hand the heads, short of knowing the lane;
- the lane ahead (truth, rebuilt from the synthetic dataset's ``dataset.yml``): the lane at 1, 2.5, 5
  and 8 m past the robot's place on it, in the robot frame (x right, y forward: lateral offset, heading
  error and the bend ahead); and apart, the lane at 1 m only (the cross-track offset) and at 5 and 8 m
  only (the bend ahead);
- the obstacles in view (truth): robot-frame (x, y) of the two nearest obstacles below the robot's
  height inside the camera's field of view and 10 m (people included, where they are at that frame);
- the scene: both truths.

If the trees with the scene are far better than those without, the world puts the decision in what the
camera sees; a network that stays at the no-camera trees' level has not learnt to see it, and the rungs
between say how much geometry a reader of the image must recover. Windows are those of the training
config (``profile=quick``, K = 1), the same as the learning check's. ``rungs=a,b`` runs only those
(keys in RUNGS; the no-camera trees always run: every rung is read against them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from tqdm import tqdm

from seqdeepipc.config import hydra_main
from seqdeepipc.errors import InputError
from seqdeepipc.labels import CLASS_NAMES, N_CLASSES
from seqdeepipc.navigation import geo

LANE_AHEAD_M = (1.0, 2.5, 5.0, 8.0)
SIGHT_M = 10.0
OBSTACLES = 2
LOW_M = 0.45  # what a Go2 cannot step over (the closed loop's collision height)
SEG_CELLS = (4, 8)  # image cells (rows x cols) of the segmentation rung
BEV_CELLS = (8, 16)  # BEV cells (forward x lateral) of the BEV rung: 2 m x 2 m on the paper grid
ENCODER_PCA = 32
# the classes whose edges the edge rungs read (the worn path across grass is labelled sidewalk)
EDGE_CLASSES = tuple(CLASS_NAMES.index(n) for n in ("road", "sidewalk", "terrain", "person"))
EDGE_IMAGE_ROWS = 8  # image rows, evenly from GROUND_FROM of the height to the bottom
GROUND_FROM = 0.55  # the synthetic camera's horizon lies near 0.44 of the image height: below it, ground
EDGE_BANDS_M = ((1.5, 2.5), (3.0, 4.0), (5.0, 6.0), (7.0, 8.0))  # forward distance bands of the BEV
LANE_COLUMNS = slice(0, 2 * len(LANE_AHEAD_M))  # frame_features' lane part; the obstacles follow
LANE_FAR_FROM = 2  # the lane_far rung reads LANE_AHEAD_M[LANE_FAR_FROM:]
LANE_NEAR_COLUMNS = slice(0, 2)  # the lane at LANE_AHEAD_M[0]
LANE_FAR_COLUMNS = slice(2 * LANE_FAR_FROM, 2 * len(LANE_AHEAD_M))
OBSTACLE_COLUMNS = slice(2 * len(LANE_AHEAD_M), None)
TREE_KEYS = ("route_points", "speed", "command", "waypoints", "control", "meta")
# rung key -> its row title (the no-camera trees are the first row of every ladder)
RUNGS = {
    "encoder": f"+ the frozen encoder's pooled features (PCA {ENCODER_PCA})",
    "encoder_cells": f"+ the frozen encoder's features at every f8 cell (PCA {ENCODER_PCA})",
    "encoder_lane": "+ the lane ahead read linearly from the frozen encoder's f8 cells (ridge)",
    "seg": f"+ the segmentation ({SEG_CELLS[0]}x{SEG_CELLS[1]} image cells, labels)",
    "bev": f"+ its BEV ({BEV_CELLS[0]}x{BEV_CELLS[1]} cells, labels)",
    "seg_edges": f"+ the walkway's edges along {EDGE_IMAGE_ROWS} image rows (labels)",
    "bev_edges": f"+ the walkway's edges in {len(EDGE_BANDS_M)} BEV distance bands (labels)",
    "edges": "+ both edge rungs (labels)",
    "lane": "+ the lane ahead (truth)",
    "lane_near": f"+ the lane at {LANE_AHEAD_M[0]:g} m only (truth: the cross-track offset)",
    "lane_far": f"+ the lane at {' and '.join(f'{d:g}' for d in LANE_AHEAD_M[LANE_FAR_FROM:])} m only (truth: the bend ahead)",
    "obstacles": "+ the obstacles in view (truth)",
    "scene": "+ the scene: lane and obstacles (truth)",
}
ENCODER_RUNGS = ("encoder", "encoder_cells", "encoder_lane")
# the rungs that read the scene's truth
TRUTH_RUNGS = ("encoder_lane", "lane", "lane_near", "lane_far", "obstacles", "scene")
RIDGE_ALPHAS = tuple(10.0**e for e in range(-1, 5))  # RidgeCV's choices (leave-one-out on the training rows)


def frame_features(scene, frame, hfov_deg: float) -> np.ndarray:
    """The lane ahead (len(LANE_AHEAD_M) x 2) and the nearest OBSTACLES in view (x 2), flattened."""
    st = frame.state
    pose = (st.x, st.y, st.yaw)
    here = scene.route.project(np.array([st.x, st.y]))
    lane = scene.route.point_at(np.minimum(here + np.array(LANE_AHEAD_M), scene.route.length))
    feats = [geo.odometry_to_local(lane, None, pose).ravel()]
    prims = scene.world.primitives_at(frame.walker_clock)
    low = prims.select(prims.zmin < LOW_M)
    near = np.full((OBSTACLES, 2), (0.0, SIGHT_M))  # none in view: "nothing within sight, straight ahead"
    if len(low.center):
        rel = geo.odometry_to_local(low.center[:, :2], None, pose)
        dist = np.hypot(rel[:, 0], rel[:, 1])
        seen = (
            (rel[:, 1] > 0)
            & (dist <= SIGHT_M)
            & (np.abs(np.arctan2(rel[:, 0], rel[:, 1])) <= math.radians(hfov_deg) / 2)
        )
        order = np.argsort(np.where(seen, dist, np.inf))[:OBSTACLES]
        order = order[seen[order]]
        near[: len(order)] = rel[order]
    feats.append(near.ravel())
    return np.concatenate(feats)


def scene_table(root) -> dict[tuple[str, str, str], np.ndarray]:
    """``{(split, route, stem): features}`` for every frame of the synthetic dataset at ``root``."""
    from seqdeepipc.closed_loop.scenario import dataset_config
    from seqdeepipc.synthetic import make_route_scene, simulate

    meta, cfg = dataset_config(root)
    seed, frames = int(meta["seed"]), int(meta["frames_per_route"])
    table = {}
    jobs = [(split, i, name) for split in ("train", "test") for i, name in enumerate(meta["routes"][split])]
    for split, index, name in tqdm(jobs, desc="scene probe: rebuilding routes", unit="route"):
        scene = make_route_scene(seed, split, index, frames, cfg)
        for k, f in enumerate(simulate(scene, frames, cfg)):
            table[(split, name, f"{k:06d}")] = frame_features(scene, f, cfg.camera.hfov_deg)
    return table


def lookup(table, columns=slice(None)):
    """The trees' extra features: ``table``'s row of each window's current frame (keyed by its split)."""

    def extra(batch: dict) -> np.ndarray:
        return np.stack([table[(m["split"], m["route"], m["stem"])][columns] for m in batch["meta"]])

    return extra


def edge_features(occupied: Tensor) -> Tensor:
    """Where a class lies along each row of a B x R x C occupancy: its mean, first and last column and
    its extent, as fractions of the row (0 = left, 1 = right), -1 where the row holds none (B x R x 4)."""
    cols = torch.linspace(0.0, 1.0, occupied.shape[-1], dtype=torch.float64)
    n = occupied.sum(-1)
    mean = (occupied * cols).sum(-1) / n.clamp(min=1)
    first = torch.where(occupied, cols, torch.full_like(cols, 2.0)).amin(-1)
    last = torch.where(occupied, cols, torch.full_like(cols, -1.0)).amax(-1)
    out = torch.stack([mean, first, last, last - first], -1)
    return torch.where((n == 0)[..., None], torch.full_like(out, -1.0), out)


def frame_keys(batch: dict) -> list[tuple[str, str, str]]:
    return [(m["split"], m["route"], m["stem"]) for m in batch["meta"]]


class ImageRungs:
    """The image rungs of a batch's current frames: labelled segmentation cells, their BEV cells and
    (with ``encoder``, a net whose RGB encoder and preprocessing are used frozen) the f8 features, pooled
    and at every cell."""

    def __init__(self, input_size, encoder=None) -> None:
        from seqdeepipc.nets.bev import BevProjector

        h, w = (int(v) for v in input_size)
        self.projector = BevProjector(grid="paper", n_classes=N_CLASSES, rows=h, cols=w)
        self.image_rows = torch.linspace(GROUND_FROM * (h - 1), h - 1, EDGE_IMAGE_ROWS).round().long()
        cell_m = self.projector.forward_m / h  # the BEV's row 0 is its farthest
        self.bev_bands = [(h - int(far / cell_m), h - int(near / cell_m)) for near, far in EDGE_BANDS_M]
        self.encoder = None if encoder is None else encoder.eval()

    @torch.no_grad()
    def __call__(self, batch: dict) -> dict[str, np.ndarray]:
        from seqdeepipc.training.losses import one_hot_frames

        seg = one_hot_frames(batch["seg"][:, -1], N_CLASSES)
        bev = self.projector(seg, batch["points"][:, -1].float())
        classes = list(EDGE_CLASSES)
        # B x classes x rows (image rows / BEV distance bands) x columns, class-major in both
        image_edges = edge_features(seg[:, classes][:, :, self.image_rows] > 0)
        bands = torch.stack([bev[:, classes, a:b].amax(2) > 0 for a, b in self.bev_bands], 2)
        out = {
            "seg": F.adaptive_avg_pool2d(seg, SEG_CELLS).flatten(1).double().numpy(),
            "bev": F.adaptive_avg_pool2d(bev, BEV_CELLS).flatten(1).double().numpy(),
            "seg_edges": image_edges.flatten(1).numpy(),
            "bev_edges": edge_features(bands).flatten(1).numpy(),
        }
        if self.encoder is not None:
            f8 = self.encoder.rgb_encoder(self.encoder.preprocess(batch["rgb"][:, -1].float()))[8]
            out["encoder"] = f8.mean((2, 3)).double().numpy()
            out["encoder_cells"] = f8.flatten(1).double().numpy()
        return out


def read_windows(loaders: dict, rungs: ImageRungs) -> tuple[dict[str, dict], dict[str, list]]:
    """One pass over ``loaders`` (split -> loader): ``{rung: {(split, route, stem): features}}`` and, per
    split, the batches without their images (what the trees read), so each rung's trees reuse them."""
    tables: dict[str, dict] = {}
    windows: dict[str, list] = {}
    for split, loader in loaders.items():
        for batch in tqdm(loader, desc=f"scene probe: {split} windows", unit="batch"):
            keys = frame_keys(batch)
            for rung, rows in rungs(batch).items():
                tables.setdefault(rung, {}).update(zip(keys, rows))
            windows.setdefault(split, []).append({k: v for k, v in batch.items() if k in TREE_KEYS})
    return tables, windows


def reduce_encoder(table: dict) -> dict:
    """The encoder rung's features, projected on ENCODER_PCA principal components of its training rows."""
    from sklearn.decomposition import PCA

    keys = list(table)
    x = np.stack([table[k] for k in keys])
    train = np.array([k[0] == "train" for k in keys])
    pca = PCA(min(ENCODER_PCA, int(train.sum()), x.shape[1]), random_state=0).fit(x[train])
    return dict(zip(keys, pca.transform(x)))


def decode_lane(cells: dict, scene: dict) -> tuple[dict, float]:
    """The lane ahead predicted from ``cells`` (frame key -> features) by a ridge regression fitted on
    the training rows against ``scene``'s lane truth; and its R^2 on the test rows."""
    from sklearn.linear_model import RidgeCV
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    keys = list(cells)
    x = np.stack([cells[k] for k in keys]).astype(np.float32)
    y = np.stack([scene[k][LANE_COLUMNS] for k in keys])
    train = np.array([k[0] == "train" for k in keys])
    ridge = make_pipeline(StandardScaler(), RidgeCV(alphas=RIDGE_ALPHAS)).fit(x[train], y[train])
    return dict(zip(keys, ridge.predict(x))), float(ridge.score(x[~train], y[~train]))


def run(overrides: list[str], encoder: str = "", only: tuple[str, ...] = ()) -> dict[str, dict[str, float]]:
    """Test wp_mae / ctrl_mae of the no-camera trees and of each rung's trees (row title -> scores);
    ``only``: the RUNGS keys to run (all by default; the encoder rungs need ``encoder``)."""
    from hydra.utils import instantiate

    from seqdeepipc.config import compose_train
    from seqdeepipc.training.baselines import BlindTrees

    unknown = sorted(set(only) - set(RUNGS))
    if unknown:
        raise InputError(f"scene probe: rungs={','.join(unknown)}: expected some of {', '.join(RUNGS)}")
    default = [r for r in RUNGS if encoder or r not in ENCODER_RUNGS]
    chosen = [r for r in RUNGS if r in only] if only else default
    if not encoder and any(r in ENCODER_RUNGS for r in chosen):
        raise InputError("scene probe: the encoder rungs need encoder=<a make-pretrain weights file>")
    model = [f"model.net.pretrained={encoder}"] if encoder else []
    cfg = compose_train(["seq=1", "profile=quick", *model, *overrides])
    dm = instantiate(cfg.data)
    dm.setup("fit")
    loaders = {"train": dm.train_dataloader()}
    dm.setup("test")
    loaders["test"] = dm.test_dataloader()
    # rebuilding every route's scene takes minutes: only for the rungs that read its truth
    scene = scene_table(cfg.data.root) if set(chosen) & set(TRUTH_RUNGS) else {}
    net = instantiate(cfg.model.net) if encoder else None
    images, windows = read_windows(loaders, ImageRungs(cfg.data.input_size, net))

    def decoded_lane(cells: dict, truth: dict) -> dict:
        table, r2 = decode_lane(cells, truth)
        print(
            f"scene probe: the lane read linearly from the encoder's f8 cells, test R^2 {r2:.3f}", flush=True
        )
        return table

    features = {
        "encoder": lambda: lookup(reduce_encoder(images["encoder"])),
        "encoder_cells": lambda: lookup(reduce_encoder(images["encoder_cells"])),
        "encoder_lane": lambda: lookup(decoded_lane(images["encoder_cells"], scene)),
        "seg": lambda: lookup(images["seg"]),
        "bev": lambda: lookup(images["bev"]),
        "seg_edges": lambda: lookup(images["seg_edges"]),
        "bev_edges": lambda: lookup(images["bev_edges"]),
        "edges": lambda: lookup(
            {k: np.concatenate([v, images["bev_edges"][k]]) for k, v in images["seg_edges"].items()}
        ),
        "lane": lambda: lookup(scene, LANE_COLUMNS),
        "lane_near": lambda: lookup(scene, LANE_NEAR_COLUMNS),
        "lane_far": lambda: lookup(scene, LANE_FAR_COLUMNS),
        "obstacles": lambda: lookup(scene, OBSTACLE_COLUMNS),
        "scene": lambda: lookup(scene),
    }
    rungs = {"no-camera trees": None, **{RUNGS[r]: features[r]() for r in chosen}}
    scores = {}
    with torch.no_grad():
        for name, extra in tqdm(rungs.items(), desc="scene probe: trees", unit="rung"):
            trees = BlindTrees(extra=extra)
            for batch in windows["train"]:
                trees.observe(batch)
            trees.fit()
            for batch in windows["test"]:
                trees.update(batch)
            scores[name] = trees.compute()
    return scores


@dataclass
class ProbeConfig:
    PASSTHROUGH: ClassVar[str] = "train"  # every other key=value argument: an override of the training config
    train: list[str] = field(default_factory=list)  # overrides of seq=1 profile=quick (data.root=..., ...)
    encoder: str = ""  # a make-pretrain weights file for the encoder rungs (the overrides' model= reads it)
    rungs: list[str] = field(default_factory=list)  # RUNGS keys to run (default: all that can)


@hydra_main("study.scene_probe", schema=ProbeConfig)
def main(cfg: ProbeConfig) -> None:
    scores = run(list(cfg.train), str(cfg.encoder), tuple(cfg.rungs))
    base = scores["no-camera trees"]
    print("| trees | wp_mae | ctrl_mae |\n|---|---:|---:|")
    for name, s in scores.items():
        cells = [
            f"{s[f'test/{m}']:.4f} ({s[f'test/{m}'] / base[f'test/{m}']:.2f}×)"
            for m in ("wp_mae", "ctrl_mae")
        ]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
