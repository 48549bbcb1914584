"""``python -m seqdeepipc.synthetic.preview out=realism.png [seed=S] [frames=N] [width=W]``: one frame,
clean and with each effect.

The top row is the RGB, the bottom row the depth (range, NaN black; the flicker column shows the range
error it adds). Each column switches on one realism effect at its configured numbers; the last has all.
The frame is the one of the route with the fastest turn, so the motion blur shows; the auto-exposure
and occlusion columns force a swing of the largest configured size and a person at the middle of
the configured range, which otherwise come at random.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import MISSING

from seqdeepipc.config import hydra_main
from seqdeepipc.synthetic.camera import mounted_camera_pose
from seqdeepipc.synthetic.realism import Occluder, SensorRealism, flicker_range
from seqdeepipc.synthetic.writer import SyntheticConfig, make_route_scene, simulate

COLUMNS = ("clean", "depth_holes", "depth_flicker", "motion_blur", "auto_exposure", "close_occlusion", "all")


def _sensor(cfg: SyntheticConfig, scene, column: str) -> SensorRealism:
    camera_effects = ("depth_holes", "depth_flicker", "motion_blur", "auto_exposure", "close_occlusion")
    names = {"clean": (), "all": camera_effects}.get(column, (column,))
    realism = cfg.realism.only(*names)
    occ = dataclasses.replace(realism.close_occlusion, probability_per_frame=0.0)
    sensor = SensorRealism(
        dataclasses.replace(realism, close_occlusion=occ), cfg.frame_rate_hz, scene.realism_seed
    )
    if "auto_exposure" in names:
        sensor.exposure.ev, sensor.exposure.decay, sensor.exposure.start_p = (
            max(realism.auto_exposure.swing_ev),
            1.0,
            0.0,
        )
    if "close_occlusion" in names:
        c = realism.close_occlusion
        sensor.occluders.current = Occluder(
            "person",
            2,
            max(c.cover),
            float(np.mean(c.distance_m)),
            np.asarray((0.15, 0.18, 0.25), np.float32),
            0.3,
            0.0,
            age=-1,
        )
    return sensor


def render_columns(seed: int, size: tuple[int, int], frames: int) -> tuple[dict, dict]:
    """(panels, facts): per column the RGB and depth panels; the frame's time, yaw rate and blur length."""
    cfg = SyntheticConfig()
    cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, width=size[0], height=size[1]))
    scene = make_route_scene(seed, "train", 0, frames, cfg)
    traj = simulate(scene, frames, cfg)
    f = max(traj, key=lambda fr: abs(fr.state.yaw_rate))
    pose = mounted_camera_pose(cfg.camera, f.state.x, f.state.y, f.state.yaw, *f.gait)
    camera = scene.world.camera
    panels = {}
    for column in COLUMNS:
        sensor = _sensor(cfg, scene, column)
        rgb, xyz, _ = sensor.capture(
            scene.world,
            camera,
            pose,
            f.walker_clock,
            np.random.default_rng(0),
            1.0,
            f.state.yaw_rate,
            f.pitch_rate,
        )
        depth = np.linalg.norm(xyz, axis=-1)
        panels[column] = {"rgb": rgb, "depth": np.where(np.isfinite(depth), depth, np.nan)}
    _, true_range, _ = scene.world.render_linear(pose, camera, f.walker_clock)
    seen = flicker_range(cfg.realism.depth_flicker, true_range, np.random.default_rng(1))
    measured = true_range <= cfg.camera.depth_max_m
    panels["depth_flicker"]["error"] = np.where(measured, seen - np.where(measured, true_range, 0.0), np.nan)
    blur_px = abs(f.state.yaw_rate) * cfg.realism.motion_blur.exposure_s * camera.fx
    return panels, {"time_s": f.time, "yaw_rate": f.state.yaw_rate, "blur_px": blur_px, "width": size[0]}


def draw(panels: dict, facts: dict, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = panels["clean"]["rgb"].shape[:2]
    fig, axes = plt.subplots(2, len(COLUMNS), figsize=(2.6 * len(COLUMNS), 2.6 * 2 * h / w + 0.9))
    for j, column in enumerate(COLUMNS):
        p = panels[column]
        axes[0, j].imshow(p["rgb"])
        axes[0, j].set_title(column.replace("_", " "), fontsize=9)
        if "error" in p:
            lim = float(np.nanpercentile(np.abs(p["error"]), 99)) or 1.0
            axes[1, j].imshow(p["error"], cmap="coolwarm", vmin=-lim, vmax=lim)
            axes[1, j].set_xlabel(f"range error, +-{lim:.2f} m", fontsize=8)
        else:
            cmap = matplotlib.colormaps["viridis"].copy()
            cmap.set_bad("black")
            axes[1, j].imshow(np.ma.masked_invalid(p["depth"]), cmap=cmap, vmin=0.0, vmax=20.0)
            holes = float(np.isnan(p["depth"]).mean())
            axes[1, j].set_xlabel(f"no depth: {100 * holes:.0f} % of pixels", fontsize=8)
        for ax in axes[:, j]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(
        f"Sensor realism at {facts['width']} px width, t = {facts['time_s']:.2f} s, yaw rate "
        f"{facts['yaw_rate']:+.2f} rad/s (blur {facts['blur_px']:.1f} px); depth 0-20 m, black = no value",
        fontsize=9,
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


@dataclass
class PreviewConfig:
    out: str = MISSING  # the PNG to write
    seed: int = 0  # the world's seed
    frames: int = 80  # frames of route train/0 to search for a turn
    width: int = 640  # the render width (the height is 9/16 of it)


@hydra_main("synthetic.preview", schema=PreviewConfig)
def main(cfg: PreviewConfig) -> None:
    panels, facts = render_columns(cfg.seed, (cfg.width, cfg.width * 9 // 16), cfg.frames)
    print(draw(panels, facts, Path(cfg.out)))


if __name__ == "__main__":
    main()
