"""``python -m seqdeepipc.synthetic.map_figure out=DIR [seed=S] [split=train] [index=I]``: what a route
of the world is made of.

Two pictures of one generated route (``make_route_scene`` + ``simulate``, as the generator makes it):

- ``world_map.png``, top down: the walkways (road, sidewalk, the worn path across grass), the lane the
  operator keeps, the walk he made, the map's route points (each with its map error, the goal last) and
  the obstacles standing on the walkway;
- ``sidestep.png``: the camera view (RGB and labels) at the frame where the walk is farthest from the
  lane, i.e. while the operator passes an obstacle on its free side, with the map of that moment beside.

The route is the first of ``split`` whose walk leaves the lane by the most (a sidestep is what the
picture is for); ``index`` picks one instead.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import MISSING

from seqdeepipc.config import hydra_main
from seqdeepipc.labels import IGNORE_ID, PALETTE, class_index
from seqdeepipc.synthetic.camera import mounted_camera_pose
from seqdeepipc.synthetic.scene import BICYCLE, PERSON, POLE, ROAD
from seqdeepipc.synthetic.world import PATTERN_DIRT
from seqdeepipc.synthetic.writer import SyntheticConfig, make_route_scene, simulate

OBSTACLE_REACH_M = 1.5  # a walkway obstacle's centre is this close to the lane (campus: bins, bollards, ...)
WALKWAY_OBSTACLE_IDS = (IGNORE_ID, POLE, PERSON, BICYCLE)


def walkway_obstacles(scene) -> np.ndarray:
    """Indices of the static primitives standing on or beside the lane (bins, bollards, bicycles, groups)."""
    p = scene.world.static
    if not len(p.center):
        return np.zeros(0, dtype=int)
    near = scene.route.distance(p.center[:, :2]) < OBSTACLE_REACH_M
    return np.flatnonzero(near & np.isin(p.cls, WALKWAY_OBSTACLE_IDS) & (p.zmin < 0.45))


def walk_of(scene, frames: int, cfg: SyntheticConfig):
    """(trajectory, robot positions F x 2, distance of each from the lane)."""
    traj = simulate(scene, frames, cfg)
    xy = np.array([[f.state.x, f.state.y] for f in traj])
    return traj, xy, scene.route.distance(xy)


def pick_route(seed: int, split: str, frames: int, cfg: SyntheticConfig, tries: int) -> int:
    """The route index among the first ``tries`` whose walk strays farthest from the lane."""
    best = [
        walk_of(make_route_scene(seed, split, i, frames, cfg), frames, cfg)[2].max() for i in range(tries)
    ]
    return int(np.argmax(best))


def label_image(labels: np.ndarray) -> np.ndarray:
    """trainIds (255 = no class) -> the class palette (index 0 = none, black)."""
    return np.asarray(PALETTE, dtype=np.uint8)[class_index(labels).clip(0, len(PALETTE) - 1)]


def draw_map(ax, scene, xy: np.ndarray, obstacles: np.ndarray, window=None) -> None:
    """Walkways, lane, walk, route points and obstacles on ``ax`` (world metres; ``window`` zooms)."""
    from matplotlib.patches import Polygon

    for s in scene.world.strips:
        a, b = np.asarray(s.start), np.asarray(s.end)
        u = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
        n = np.array([-u[1], u[0]]) * s.half_width
        a, b = a - u * s.half_width, b + u * s.half_width
        if s.cls == ROAD:
            color = (0.55, 0.55, 0.57)
        elif s.pattern == PATTERN_DIRT:
            color = (0.72, 0.60, 0.42)
        else:
            color = (0.85, 0.80, 0.72)
        ax.add_patch(Polygon([a + n, b + n, b - n, a - n], closed=True, color=color, lw=0, zorder=1))
    lane = scene.route.points
    ax.plot(lane[:, 0], lane[:, 1], "--", color="tab:blue", lw=1.0, label="lane (reference)", zorder=3)
    ax.plot(xy[:, 0], xy[:, 1], "-", color="black", lw=1.3, label="walk", zorder=4)
    p = scene.world.static
    if len(obstacles):
        colors = label_image(p.cls[obstacles]) / 255.0  # their class colours (a bin: black)
        ax.scatter(*p.center[obstacles, :2].T, s=14, c=colors, edgecolors="white", linewidths=0.4,
                   label="obstacles on the walkway", zorder=5)  # fmt: skip
    rp = scene.route_point_xy
    ax.scatter(rp[:-1, 0], rp[:-1, 1], marker="o", s=60, facecolors="none", edgecolors="red", lw=1.5,
               label="map route points", zorder=6)  # fmt: skip
    ax.scatter(rp[-1:, 0], rp[-1:, 1], marker="*", s=140, color="red", label="goal (map)", zorder=6)
    ax.plot(xy[:1, 0], xy[:1, 1], "o", color="green", ms=6, label="start", zorder=6)
    ax.set_aspect("equal")
    if window is not None:
        (x0, y0), (x1, y1) = window
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    else:
        lo, hi = np.minimum(xy.min(0), rp.min(0)) - 8, np.maximum(xy.max(0), rp.max(0)) + 8
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def draw(seed: int, split: str, index: int | None, frames: int, width: int, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = SyntheticConfig()
    cfg = dataclasses.replace(
        cfg, camera=dataclasses.replace(cfg.camera, width=width, height=width * 9 // 16)
    )
    index = pick_route(seed, split, frames, cfg, 8) if index is None else index
    scene = make_route_scene(seed, split, index, frames, cfg)
    traj, xy, off = walk_of(scene, frames, cfg)
    obstacles = walkway_obstacles(scene)
    out.mkdir(parents=True, exist_ok=True)

    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    draw_map(ax, scene, xy, obstacles)
    spacing = np.hypot(*np.diff(np.r_[xy[:1], scene.route_point_xy], axis=0).T)
    ax.set_title(
        f"route {split}/{index} (seed {seed}): {len(scene.route_point_xy)} route points, median "
        f"{np.median(spacing):.0f} m apart; walk {off.mean():.2f} m from the lane on average",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    paths = [out / "world_map.png"]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)

    f = traj[int(np.argmax(off))]
    pose = mounted_camera_pose(cfg.camera, f.state.x, f.state.y, f.state.yaw, *f.gait)
    img, _, labels = scene.world.render_linear(pose, scene.world.camera, f.walker_clock)
    rgb = (np.clip(img, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.6), gridspec_kw={"width_ratios": [16, 16, 9]})
    axes[0].imshow(rgb)
    axes[0].set_title(f"camera at t = {f.time:.1f} s, {off.max():.2f} m beside the lane", fontsize=9)
    axes[1].imshow(label_image(labels))
    axes[1].set_title("labels (Cityscapes palette; an unlabelled bin is black)", fontsize=9)
    for a in axes[:2]:
        a.set_xticks([])
        a.set_yticks([])
    c = np.array([f.state.x, f.state.y])
    draw_map(axes[2], scene, xy, obstacles, window=(c - 9, c + 9))
    axes[2].plot(*c, "^", color="magenta", ms=8, zorder=7)
    axes[2].set_title("the map there (robot: magenta)", fontsize=9)
    fig.tight_layout()
    paths.append(out / "sidestep.png")
    fig.savefig(paths[1], dpi=110)
    plt.close(fig)
    return paths


@dataclass
class MapFigureConfig:
    out: str = MISSING  # the folder for world_map.png and sidestep.png
    seed: int = 0  # the worlds' seed
    split: str = "train"  # the split whose routes are searched
    index: int | None = None  # the route index; null = the widest sidestep of the first 8
    frames: int = 200  # frames of the route
    width: int = 640  # the render width (the height is 9/16 of it)


@hydra_main("synthetic.map_figure", schema=MapFigureConfig)
def main(cfg: MapFigureConfig) -> None:
    for p in draw(cfg.seed, cfg.split, cfg.index, cfg.frames, cfg.width, Path(cfg.out)):
        print(p)


if __name__ == "__main__":
    main()
