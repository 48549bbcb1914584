"""Pictures of closed-loop episodes: a top-down map per episode and an animated GIF of a few.

The map shows the campus from above (ground strips, obstacles, people's walking lines), the route, its
route points, the path walked (grey while the oracle walked the handover, coloured by time after) and
every infraction. A GIF frame shows the camera view, a robot-centred plan (route and route points from
the truth, the runtime's route points and predicted waypoints), the predicted BEV when the network has
one, and the joystick bars.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from seqdeepipc.closed_loop.episode import EpisodeResult
from seqdeepipc.closed_loop.scenario import Scenario
from seqdeepipc.labels import PALETTE, class_index
from seqdeepipc.synthetic.scene import BOX

COMMANDS = {0: "straight", 1: "left", 2: "right"}
PANEL = 144  # pixel height of every GIF panel
PLAN_RIGHT_M = 8.0  # the plan panel spans x in [-8, 8] m (right) and y in [-2, 14] m (forward)
PLAN_BACK_M = 2.0


def _rgb01(train_id: int, lighten: float = 0.0) -> tuple[float, float, float]:
    c = np.asarray(PALETTE[int(class_index(train_id))], dtype=float) / 255.0
    return tuple(c + (1.0 - c) * lighten)


# ---------------------------------------------------------------------------------------------- map
def draw_map(
    scenario: Scenario,
    result: EpisodeResult,
    path: str | Path,
    score: float | None = None,
    goal_radius_m: float = 1.5,
) -> Path:
    """Write the top-down map of one episode as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon

    world, route = scenario.world, scenario.route
    pts = np.vstack([route.points, result.path])
    lo, hi = pts.min(0) - 6.0, pts.max(0) + 6.0
    span = float(max(hi - lo))
    centre = (lo + hi) / 2
    lo, hi = centre - span / 2, centre + span / 2
    fig, ax = plt.subplots(figsize=(7.0, 7.4), dpi=110)
    ax.set_facecolor(_rgb01(9, 0.55))  # terrain
    for s in world.strips:
        a, b = np.asarray(s.start, float), np.asarray(s.end, float)
        u = (b - a) / max(float(np.hypot(*(b - a))), 1e-9)
        n = np.array([-u[1], u[0]]) * s.half_width
        a, b = a - u * s.half_width, b + u * s.half_width
        ax.add_patch(
            Polygon([a + n, b + n, b - n, a - n], closed=True, color=_rgb01(s.cls, 0.55), lw=0, zorder=1)
        )
    prims = world.static
    corners = world._static_corners if len(prims) else np.zeros((0, 8, 3))
    for i in range(len(prims)):
        c = prims.center[i, :2]
        r = float(prims.bounding_radius()[i])
        if np.any(c + r < lo) or np.any(c - r > hi):
            continue
        low = bool(prims.zmin[i] < 0.45)
        style = dict(color=_rgb01(int(prims.cls[i]), 0.0 if low else 0.5), alpha=1.0 if low else 0.35, lw=0,
                     zorder=3 if low else 2)  # fmt: skip
        if prims.kind[i] == BOX:
            ax.add_patch(Polygon(corners[i][[0, 2, 6, 4], :2], closed=True, **style))
        else:
            ax.add_patch(Circle(c, float(prims.size[i, 0]), **style))
    for w in world.walkers:
        ax.plot([w.a[0], w.b[0]], [w.a[1], w.b[1]], ":", color=_rgb01(11), lw=1.2, zorder=4)
    ax.plot(route.points[:, 0], route.points[:, 1], "--", color="k", lw=1.2, zorder=5, label="route")
    rp = scenario.route_points_xy
    ax.scatter(rp[:-1, 0], rp[:-1, 1], s=36, facecolor="white", edgecolor="k", zorder=6, label="route points")
    for k, (x, y) in enumerate(rp[:-1]):
        ax.annotate(str(k + 1), (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7, zorder=7)
    ax.add_patch(Circle(route.points[-1], goal_radius_m, fill=False, ls=":", color="goldenrod", zorder=6))
    ax.scatter(*route.points[-1], marker="*", s=180, color="gold", edgecolor="k", zorder=7, label="goal")
    ax.scatter(*route.points[0], marker="^", s=70, color="limegreen", edgecolor="k", zorder=7, label="start")
    walked = result.path
    if len(walked) > 1:
        ticks = scenario.config.substeps()
        helper = np.repeat(result.trace["handover"], ticks)[: len(walked) - 1]
        seg = np.stack([walked[:-1], walked[1:]], axis=1)
        colours = plt.cm.viridis(np.linspace(0.0, 1.0, len(seg)))
        if (~helper).any():
            policy_part = LineCollection(seg[~helper], colors=colours[~helper], linewidths=2.4, zorder=8)
            policy_part.set_label("walked (policy; colour = time)")
            ax.add_collection(policy_part)
        if helper.any():
            handover = LineCollection(seg[helper], colors="0.45", linewidths=2.4, linestyles=":", zorder=8)
            handover.set_label("walked (oracle handover)")
            ax.add_collection(handover)
    for inf in result.infractions:
        ax.scatter([inf.x], [inf.y], marker="X", s=140, color="red", edgecolor="k", zorder=9)
        ax.annotate(f"{inf.kind}\n{inf.detail}", (inf.x, inf.y), xytext=(6, -14), textcoords="offset points",
                    fontsize=7, color="darkred", zorder=9)  # fmt: skip
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    head = f"{result.split}/{result.scenario} · {result.policy} · {result.outcome}"
    tail = f"completion {result.completion_pct:.0f}%" + ("" if score is None else f" · score {score:.1f}")
    ax.set_title(f"{head}\n{tail} · {result.distance_m:.1f} m in {result.time_s:.1f} s", fontsize=10)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------- GIF
def world_to_local(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """World (east, north) points -> the robot's local frame (x right, y forward), metres."""
    x, y, yaw = pose
    d = np.asarray(points, dtype=float).reshape(-1, 2) - np.array([x, y])
    forward = math.cos(yaw) * d[:, 0] + math.sin(yaw) * d[:, 1]
    left = -math.sin(yaw) * d[:, 0] + math.cos(yaw) * d[:, 1]
    return np.stack([-left, forward], -1)


def _plan_px(local: np.ndarray) -> np.ndarray:
    span = 2 * PLAN_RIGHT_M
    u = (local[:, 0] + PLAN_RIGHT_M) / span * PANEL
    v = (span - PLAN_BACK_M - local[:, 1]) / span * PANEL
    return np.stack([u, v], -1).round().astype(np.int32)


def _text(
    img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.38, colour=(255, 255, 255)
) -> None:
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def plan_panel(scenario: Scenario, frame: dict) -> np.ndarray:
    """Robot-centred plan: route (black), route points (white), the runtime's route points (magenta) and
    predicted waypoints (cyan)."""
    img = np.full((PANEL, PANEL, 3), 235, dtype=np.uint8)
    pose = frame["pose"]
    route = _plan_px(world_to_local(scenario.route.dense[::10], pose))
    cv2.polylines(img, [route.reshape(-1, 1, 2)], False, (40, 40, 40), 1, cv2.LINE_AA)
    for u, v in _plan_px(world_to_local(scenario.route_points_xy, pose)):
        cv2.circle(img, (int(u), int(v)), 4, (255, 255, 255), -1)
        cv2.circle(img, (int(u), int(v)), 4, (0, 0, 0), 1)
    info = frame.get("info") or {}
    if info.get("route_points") is not None:
        for u, v in _plan_px(np.asarray(info["route_points"]).reshape(-1, 2)):
            cv2.drawMarker(img, (int(u), int(v)), (200, 0, 200), cv2.MARKER_TILTED_CROSS, 9, 2)
    if info.get("waypoints") is not None:
        for u, v in _plan_px(np.asarray(info["waypoints"]).reshape(-1, 2)):
            cv2.circle(img, (int(u), int(v)), 3, (0, 170, 220), -1)
    robot = _plan_px(np.array([[0.0, 0.0], [-0.3, -0.5], [0.3, -0.5]]) + np.array([0.0, 0.35]))
    cv2.fillPoly(img, [robot.reshape(-1, 1, 2)], (220, 60, 30))
    return img


def bev_panel(bev: np.ndarray) -> np.ndarray:
    """A BEV class map (rows x cols, row 0 farthest) in the Cityscapes palette, PANEL pixels high."""
    palette = np.asarray(PALETTE, dtype=np.uint8)
    img = palette[np.clip(bev, 0, len(palette) - 1)]
    width = int(min(2 * PANEL, round(PANEL * bev.shape[1] / max(1, bev.shape[0]))))
    return cv2.resize(img, (width, PANEL), interpolation=cv2.INTER_NEAREST)


def bars_panel(frame: dict, title: str) -> np.ndarray:
    """Joystick bars (lx, ly, rx in [-1, 1]), time, who walks, command and fallback."""
    img = np.full((PANEL, 150, 3), 30, dtype=np.uint8)
    _text(img, title[:24], (4, 14), 0.36)
    info = frame.get("info") or {}
    who = "oracle handover" if frame["handover"] else ("policy" if not info.get("fallback") else "fallback")
    _text(img, f"t={frame['time_s']:5.2f}s {who}", (4, 30), 0.36)
    if info.get("command") is not None:
        _text(img, f"command {COMMANDS.get(int(info['command']), info['command'])}", (4, 46), 0.36)
    if info.get("fallback"):
        _text(img, str(info["fallback"])[:22], (4, 46), 0.36, (255, 180, 80))
    for k, (name, value) in enumerate(zip(("lx", "ly", "rx"), frame["joystick"][:3])):
        y = 66 + 24 * k
        cv2.rectangle(img, (30, y), (140, y + 12), (90, 90, 90), 1)
        mid = 85
        end = int(round(mid + 55 * float(np.clip(value, -1, 1))))
        cv2.rectangle(img, (min(mid, end), y + 1), (max(mid, end), y + 11), (80, 200, 120), -1)
        cv2.line(img, (mid, y - 2), (mid, y + 14), (200, 200, 200), 1)
        _text(img, name, (4, y + 10), 0.36)
    return img


def gif_frame(scenario: Scenario, frame: dict, title: str) -> np.ndarray:
    """One GIF frame: camera | plan | BEV (when predicted) | bars, all PANEL pixels high."""
    panels = []
    if frame.get("rgb") is not None:
        rgb = frame["rgb"]
        width = int(round(PANEL * rgb.shape[1] / rgb.shape[0]))
        panels.append(cv2.resize(rgb, (width, PANEL), interpolation=cv2.INTER_NEAREST))
    panels.append(plan_panel(scenario, frame))
    bev = (frame.get("info") or {}).get("bev")
    if bev is not None:
        panels.append(bev_panel(np.asarray(bev)))
    panels.append(bars_panel(frame, title))
    return np.concatenate(panels, axis=1)


def write_gif(
    episodes: Sequence[tuple[Scenario, EpisodeResult]],
    path: str | Path,
    fps: float = 4.0,
    max_frames: int = 400,
) -> Path | None:
    """An animated GIF of the recorded frames of ``episodes`` (None when none was recorded)."""
    from PIL import Image

    frames = []
    for scenario, result in episodes:
        title = f"{result.scenario} {result.policy}"
        frames.extend(gif_frame(scenario, f, title) for f in result.frames)
    frames = frames[: int(max_frames)]
    if not frames:
        return None
    width = max(f.shape[1] for f in frames)
    padded = [np.pad(f, ((0, 0), (0, width - f.shape[1]), (0, 0))) for f in frames]
    images = [Image.fromarray(f) for f in padded]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)), loop=0)
    return path
