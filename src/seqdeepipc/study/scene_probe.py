"""Is what the operator reacts to in the scene, not in the route inputs? Trees with and without it.

``python -m seqdeepipc.study.scene_probe [data.root=...] [TRAINING OVERRIDE ...]`` fits the learning
check's no-camera trees (``training.baselines.BlindTrees``: [rp1, rp2, speed, command]) and the same
trees given the scene's truth as well, then scores both on the test windows. The truth is what a perfect
perception of the camera would give, rebuilt from the synthetic dataset's ``dataset.yml``:

- the lane ahead: the lane at 1, 2.5, 5 and 8 m past the robot's place on it, in the robot frame
  (x right, y forward: lateral offset, heading error and the bend ahead);
- what stands ahead: robot-frame (x, y) of the two nearest obstacles below the robot's height inside the
  camera's field of view and 10 m (people included, where they are at that frame).

If the trees with the scene are far better than those without, the world puts the decision in what the
camera sees; a network that stays at the no-camera trees' level has not learnt to see it. Windows are
those of the training config (``profile=quick``, K = 1), the same as the learning check's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch
from tqdm import tqdm

from seqdeepipc.config import hydra_main
from seqdeepipc.navigation import geo

LANE_AHEAD_M = (1.0, 2.5, 5.0, 8.0)
SIGHT_M = 10.0
OBSTACLES = 2
LOW_M = 0.45  # what a Go2 cannot step over (the closed loop's collision height)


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
    from seqdeepipc.data.synthetic import make_route_scene, simulate

    meta, cfg = dataset_config(root)
    seed, frames = int(meta["seed"]), int(meta["frames_per_route"])
    table = {}
    jobs = [(split, i, name) for split in ("train", "test") for i, name in enumerate(meta["routes"][split])]
    for split, index, name in tqdm(jobs, desc="scene probe: rebuilding routes", unit="route"):
        scene = make_route_scene(seed, split, index, frames, cfg)
        for k, f in enumerate(simulate(scene, frames, cfg)):
            table[(split, name, f"{k:06d}")] = frame_features(scene, f, cfg.camera.hfov_deg)
    return table


def scene_of(table):
    """The trees' extra features: each window's current frame in ``table`` (keyed by its split)."""

    def extra(batch: dict) -> np.ndarray:
        return np.stack([table[(m["split"], m["route"], m["stem"])] for m in batch["meta"]])

    return extra


def run(overrides: list[str]) -> dict[str, dict[str, float]]:
    """Test wp_mae / ctrl_mae of the no-camera trees and of the trees that also see the scene."""
    from hydra.utils import instantiate

    from seqdeepipc.config import compose_train
    from seqdeepipc.training.baselines import BlindTrees

    cfg = compose_train(["seq=1", "profile=quick", *overrides])
    dm = instantiate(cfg.data)
    table = scene_table(cfg.data.root)
    dm.setup("fit")
    route_only, seeing = BlindTrees(), BlindTrees(extra=scene_of(table))
    with torch.no_grad():
        for batch in tqdm(dm.train_dataloader(), desc="scene probe: training windows", unit="batch"):
            route_only.observe(batch)
            seeing.observe(batch)
        route_only.fit()
        seeing.fit()
        dm.setup("test")
        for batch in tqdm(dm.test_dataloader(), desc="scene probe: test windows", unit="batch"):
            route_only.update(batch)
            seeing.update(batch)
    return {"no-camera trees": route_only.compute(), "trees that see the scene": seeing.compute()}


@dataclass
class ProbeConfig:
    PASSTHROUGH: ClassVar[str] = "train"  # every key=value argument: an override of the training config
    train: list[str] = field(default_factory=list)  # overrides of seq=1 profile=quick (data.root=..., ...)


@hydra_main("study.scene_probe", schema=ProbeConfig)
def main(cfg: ProbeConfig) -> None:
    scores = run(list(cfg.train))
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
