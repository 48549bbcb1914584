"""Look at exactly what the loader hands a network, window by window, with a checkpoint's predictions.

::

    python -m seqdeepipc.data.view root=ROOT [route=NAME[,NAME..]] [split=test] [seq=3] [windows=8]
                                        [indices=I[,I..]] [ckpt=PATH] [out=DIR] [max_routes=3]
                                        [variant=paper] [size=HxW] [fps=2] [dpi=80] [progress=true]

For each chosen window one PNG: per input frame (oldest first, the last is the current one) the RGB
frame, the class labels, the depth target and the BEV, all taken from the batch the data module
builds (``Go2DataModule`` -> ``WindowDataset`` -> ``collate``); the BEV is splatted from the labels and
the batch's ``points`` by the model's own grid (``BevProjector``); beside them the plan in the robot
frame (x right, y forward: target waypoints, route points on the current BEV), the command, the speed
and the control target. With ``ckpt=`` the network is rebuilt from the checkpoint alone
(``seqdeepipc.nets.bundle``) and the data module from its input spec and data options, so the windows are
the ones it trained on; its predictions (segmentation, depth, BEV of the predicted labels, waypoints,
control head) appear beside the targets. Each route also gets a GIF of its windows.

Arguments: ``windows=N`` is a count, spread evenly over each route (``windows=0``: every window);
``indices=3,17`` lists window indices within the route instead. Without ``route=`` the first
``max_routes`` routes of the split are shown. ``out`` defaults to ``<paths.log_dir>/view/<dataset>``
(``./logs/view/<dataset>``, or under ``$SEQDEEPIPC_ROOT``). Files: ``<out>/<split>/<route>/
w<index>_<stem>.png`` and ``<out>/<split>/<route>.gif``.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.animation import PillowWriter  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from omegaconf import MISSING  # noqa: E402
from torch import Tensor, nn  # noqa: E402

from seqdeepipc.config import check_seq, compose_train, default_root_dir, hydra_main, parse_size  # noqa: E402
from seqdeepipc.data import layout  # noqa: E402
from seqdeepipc.data.datamodule import Go2DataModule  # noqa: E402
from seqdeepipc.data.figures import bev_labels, colorize, draw_control, draw_plan, projector_extent  # noqa: E402
from seqdeepipc.data.windows import WindowDataset, collate  # noqa: E402
from seqdeepipc.errors import InputError  # noqa: E402
from seqdeepipc.navigation.geo import COMMAND_NAMES  # noqa: E402
from seqdeepipc.nets.bev import BevProjector  # noqa: E402


@dataclass
class ViewConfig:
    root: str = MISSING  # the dataset root: train_routes/, val_routes/, test_routes/
    route: list[str] | None = None  # the routes to show; null = the first max_routes of the split
    split: str = "test"  # train | val | test
    seq: int | None = None  # K; null = 3 (the training default) unless the checkpoint says otherwise
    windows: int = 8  # windows per route, spread evenly over it; 0 = every window
    indices: list[int] | None = None  # these window indices of each route instead
    ckpt: str | None = None  # a training checkpoint: its windows, and its predictions beside the targets
    out: str | None = None  # null = <paths.log_dir>/view/<dataset>
    max_routes: int = 3  # routes shown without route=
    variant: str | None = None  # paper | authors; null = paper unless the checkpoint says otherwise
    size: str | None = None  # the input H x W; null = the training config's (or the checkpoint's)
    fps: float = 2.0  # the GIFs' frame rate
    dpi: int = 80  # the figures' resolution
    progress: bool = True  # the progress bar


# Data-module options that only steer loading, not what a window holds: the viewer sets its own.
LOADER_ONLY = (
    "root", "batch_size", "num_workers", "pin_memory", "persistent_workers", "drop_last", "seed", "limit_routes",
    "cache", "cache_build", "cache_dtype", "cache_dir",
)  # fmt: skip
DEPTH_CMAP = plt.get_cmap("magma").with_extremes(bad="#4aa3ff")  # invalid (NaN) depth in light blue


# ---------------------------------------------------------------------------------------------
# arguments
# ---------------------------------------------------------------------------------------------


def parse_windows(spec: Any) -> int | list[int] | None:
    """``"8"`` / 8 -> a count; ``"3,17"`` / ``"7,"`` / a list -> window indices; ``"all"`` -> None."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        count: int | list[int] | None = spec
    elif isinstance(spec, list | tuple):
        count = [int(v) for v in spec]
    else:
        text = str(spec).strip()
        if text == "all":
            return None
        try:
            count = [int(v) for v in text.split(",") if v.strip()] if "," in text else int(text)
        except ValueError:
            raise InputError(
                f"windows={spec!r}: expected a count (8), window indices (3,17 or 7,) or all"
            ) from None
    if isinstance(count, int) and count < 1:
        raise InputError(f"windows={spec!r}: the count must be >= 1")
    if isinstance(count, list) and (not count or min(count) < 0):
        raise InputError(f"windows={spec!r}: window indices must be >= 0")
    return count


def pick_windows(n_windows: int, spec: int | list[int] | None, route: str) -> list[int]:
    """Window indices within a route of ``n_windows`` windows: all, ``spec`` evenly spaced, or as listed."""
    if spec is None or (isinstance(spec, int) and spec >= n_windows):
        return list(range(n_windows))
    if isinstance(spec, int):
        return sorted({int(round(v)) for v in np.linspace(0, n_windows - 1, spec)})
    bad = [i for i in spec if i >= n_windows]
    if bad:
        raise InputError(
            f"windows={','.join(map(str, spec))}: route {route} has {n_windows} windows "
            f"(0..{n_windows - 1}); {bad} out of range"
        )
    return list(dict.fromkeys(spec))


# ---------------------------------------------------------------------------------------------
# the data module and the network
# ---------------------------------------------------------------------------------------------


def default_options(seq: int = 3, variant: str = "paper") -> tuple[dict[str, Any], dict[str, Any], Path]:
    """(data options, variant switches, paths.log_dir) of the training config for K = ``seq``.

    Composes conf/train.yaml, so the viewer's defaults are the training defaults by construction.
    """
    from omegaconf import OmegaConf

    if variant not in ("paper", "authors"):
        raise InputError(f"variant={variant!r}: expected paper or authors")
    cfg = compose_train([f"seq={seq}", f"variant={variant}"])
    data = OmegaConf.to_container(cfg.data, resolve=True)
    return data, OmegaConf.to_container(cfg.variant, resolve=True), Path(cfg.paths.log_dir)


def datamodule_options(data: dict[str, Any], input_spec: dict[str, Any] | None = None) -> dict[str, Any]:
    """The data options that decide what a window holds (Go2DataModule arguments), spec applied last."""
    accepted = set(inspect.signature(Go2DataModule.__init__).parameters) - {"self", *LOADER_ONLY}
    opts = {k: v for k, v in data.items() if k in accepted}
    for key, value in (input_spec or {}).items():
        if key in accepted:
            opts[key] = value
    return opts


def find_bev_projector(net: nn.Module | None) -> BevProjector | None:
    """The network's BEV projector (``net.bev`` or any submodule), None for nets without a BEV."""
    if net is None:
        return None
    found = getattr(net, "bev", None)
    if isinstance(found, BevProjector):
        return found
    return next((m for m in net.modules() if isinstance(m, BevProjector)), None)


def make_projector(net: nn.Module | None, grid: str, input_size: tuple[int, int]) -> BevProjector:
    """The model's BEV grid: the net's own projector, else ``grid`` at the input size (the nets' rule:
    the BEV has the image's H x W)."""
    return find_bev_projector(net) or BevProjector(grid=grid, rows=input_size[0], cols=input_size[1])


@dataclass
class Setup:
    """What a view needs: the data module, the split's dataset, the BEV grid, the net (or None)."""

    datamodule: Go2DataModule
    dataset: WindowDataset
    projector: BevProjector
    net: nn.Module | None
    log_dir: Path
    net_name: str | None = None


def setup(
    root: str | Path,
    split: str = "test",
    seq: int | None = None,
    ckpt: str | Path | None = None,
    variant: str | None = None,
    input_size: tuple[int, int] | None = None,
) -> Setup:
    """Build the data module (from the checkpoint's spec and data options when given) and the net."""
    if split not in layout.SPLITS:
        raise InputError(f"split={split!r}: expected one of {', '.join(layout.SPLITS)}")
    net, bundle = None, {}
    if ckpt is not None:
        from seqdeepipc.nets.bundle import load, read_bundle

        bundle = read_bundle(ckpt)
        net = load(ckpt)
    spec = dict(bundle.get("input_spec", {}))
    trained = bundle.get("config") or {}
    if spec and seq is not None and int(seq) != int(spec["seq_len"]):
        raise InputError(
            f"seq={seq} conflicts with {ckpt}: input_spec.seq_len = {spec['seq_len']} (leave seq out)"
        )
    if spec and input_size is not None and tuple(input_size) != tuple(spec["input_size"]):
        raise InputError(
            f"input_size={input_size} conflicts with {ckpt}: input_spec.input_size = {spec['input_size']}"
        )
    trained_variant = (trained.get("variant") or {}).get("name")
    if variant is not None and trained_variant is not None and variant != trained_variant:
        raise InputError(f"variant={variant} conflicts with {ckpt}: trained with variant={trained_variant}")
    k = int(spec["seq_len"]) if spec else check_seq(seq if seq is not None else 3)
    data, switches, log_dir = default_options(k, variant or trained_variant or "paper")
    # the checkpoint's resolved training config wins over the defaults, key by key
    data = {**data, **(trained.get("data") or {})}
    switches = {**switches, **(trained.get("variant") or {})}
    opts = datamodule_options(data, spec)
    if input_size is not None:
        opts["input_size"] = tuple(input_size)
    opts["seq_len"] = k
    datamodule = Go2DataModule(root, num_workers=0, batch_size=1, cache="none", **opts)  # raw = packed
    if not layout.split_dir(root, split).is_dir():
        present = [s for s in layout.SPLITS if layout.split_dir(root, s).is_dir()]
        raise FileNotFoundError(
            f"{layout.split_dir(root, split)}: no such folder; a dataset root holds "
            f"{{train,val,test}}_routes/<route>/ (found: {', '.join(present) or 'none'})"
        )
    dataset = datamodule.dataset(split)
    projector = make_projector(net, switches.get("bev_grid", "paper"), datamodule.input_size)
    name = bundle.get("net_name")
    return Setup(datamodule, dataset, projector, net, log_dir, name)


# ---------------------------------------------------------------------------------------------
# what to draw
# ---------------------------------------------------------------------------------------------


def labels_bev(projector: BevProjector, labels: Tensor, points: Tensor) -> Tensor:
    """BEV occupancy K x C x Hb x Wb of class ids ``labels`` K x H x W at ``points`` K x 2 x H x W."""
    one_hot = torch.nn.functional.one_hot(labels.long(), projector.n_classes).permute(0, 3, 1, 2).float()
    return projector(one_hot, points)


@torch.no_grad()
def predict(net: nn.Module, sample: dict[str, Any]) -> dict[str, Tensor]:
    """The network's outputs for one window (batch of one, batch axis removed)."""
    batch = collate([sample])
    return {k: v[0] for k, v in net(batch).items()}


def panel_arrays(
    sample: dict[str, Any], projector: BevProjector, pred: dict[str, Tensor] | None = None
) -> dict[str, Any]:
    """The arrays a window's figure shows, straight from the loader's sample (and the predictions).

    Targets: ``rgb`` K x H x W x 3 uint8, ``seg`` K x H x W class ids, ``depth`` K x H x W (NaN =
    invalid), ``bev`` K x C x Hb x Wb occupancy of the labels at the sample's points and ``bev_labels``
    K x Hb x Wb, ``waypoints`` N x 2, ``route_points`` 2 x 2 (robot frame, x right, y forward),
    ``command``, ``speed``, ``control``. Predictions (the keys the net has): ``pred_seg`` (argmax),
    ``pred_depth``, ``pred_bev`` + ``pred_bev_labels`` (the net's BEV, or the projected predicted labels
    for nets without one), ``pred_waypoints``, ``pred_control``.
    """
    bev = labels_bev(projector, sample["seg"], sample["points"])
    out: dict[str, Any] = {
        "rgb": sample["rgb"].permute(0, 2, 3, 1).numpy(),
        "seg": sample["seg"].numpy(),
        "depth": sample["depth"][:, 0].numpy(),
        "bev": bev.numpy(),
        "bev_labels": bev_labels(bev.numpy()),
        "waypoints": sample["waypoints"].numpy(),
        "route_points": sample["route_points"].numpy(),
        "command": int(sample["command"]),
        "speed": sample["speed"].numpy(),
        "control": sample["control"].numpy(),
        "meta": sample["meta"],
    }
    if not pred:
        return out
    if "seg" in pred:
        out["pred_seg"] = pred["seg"].argmax(1).numpy()
    if "depth" in pred:
        out["pred_depth"] = pred["depth"][:, 0].numpy()
    if "bev" in pred:
        out["pred_bev"] = pred["bev"].numpy()
    elif "seg" in pred:
        out["pred_bev"] = projector(pred["seg"], sample["points"]).numpy()
    if "pred_bev" in out:
        out["pred_bev_labels"] = bev_labels(out["pred_bev"])
    for key in ("waypoints", "control"):
        if key in pred:
            out[f"pred_{key}"] = pred[key].numpy()
    return out


# Image columns of a window figure: (title, array key, kind); prediction columns only when present.
COLUMNS = (
    ("RGB", "rgb", "rgb"),
    ("labels", "seg", "labels"),
    ("depth target (/40 m)", "depth", "depth"),
    ("BEV (labels)", "bev_labels", "bev"),
    ("seg (pred)", "pred_seg", "labels"),
    ("depth (pred)", "pred_depth", "depth"),
    ("BEV (pred labels)", "pred_bev_labels", "bev"),
)


def window_title(arrays: dict[str, Any], window: int, net_name: str | None) -> str:
    meta = arrays["meta"]
    speed = ", ".join(f"{v:.2f}" for v in np.atleast_1d(arrays["speed"]))
    text = (
        f"{meta['split']}/{meta['route']}  window {window}  frame {meta['stem']}  "
        f"command: {COMMAND_NAMES[arrays['command']]}  speed: {speed}"
    )
    return text + (f"  model: {net_name}" if net_name else "")


def draw_window(
    fig: plt.Figure, arrays: dict[str, Any], extent: tuple[float, float, float, float], title: str
) -> dict[str, plt.Axes]:
    """Draw one window into ``fig`` (cleared first); returns the axes by name (``<key>/<frame>``,
    ``plan``, ``control``)."""
    fig.clf()
    columns = [c for c in COLUMNS if c[1] in arrays]
    k_frames = arrays["rgb"].shape[0]
    outer = fig.add_gridspec(1, 2, width_ratios=[len(columns), 1.5], wspace=0.3 / len(columns) + 0.1)
    grid = outer[0].subgridspec(k_frames, len(columns), wspace=0.04, hspace=0.12)
    side = outer[1].subgridspec(2, 1, height_ratios=[2.0, 1.0], hspace=0.45)
    axes: dict[str, plt.Axes] = {}
    left, right, near, far = extent
    for k in range(k_frames):
        stem = arrays["meta"]["frames"][k]
        for c, (name, key, kind) in enumerate(columns):
            ax = fig.add_subplot(grid[k, c])
            image = arrays[key][k]
            if kind == "rgb":
                ax.imshow(image)
            elif kind == "labels":
                ax.imshow(colorize(image), interpolation="nearest")
            elif kind == "depth":
                ax.imshow(
                    np.ma.masked_invalid(image), cmap=DEPTH_CMAP, vmin=0.0, vmax=1.0, interpolation="nearest"
                )
            else:
                ax.imshow(
                    colorize(image), extent=(left, right, near, far), origin="upper", interpolation="nearest"
                )
            ax.set_xticks([])
            ax.set_yticks([])
            if k == 0:
                ax.set_title(name, fontsize=8)
            if c == 0:
                current = " (current)" if k == k_frames - 1 else ""
                ax.set_ylabel(f"{stem}{current}", fontsize=7)
            axes[f"{key}/{k}"] = ax
    plan = fig.add_subplot(side[0])
    draw_plan(
        plan,
        arrays["bev_labels"][-1],
        extent,
        arrays["waypoints"],
        arrays["route_points"],
        arrays.get("pred_waypoints"),
        title=f"plan, command {COMMAND_NAMES[arrays['command']]}",
    )
    bars = fig.add_subplot(side[1])
    series = [("true", arrays["control"], "black")]
    if "pred_control" in arrays:
        series.append(("head (pred)", arrays["pred_control"], "tab:blue"))
    draw_control(bars, series)
    bars.tick_params(labelsize=6)
    axes["plan"], axes["control"] = plan, bars
    present = sorted(
        set(np.unique(arrays["seg"]).tolist()) | set(np.unique(arrays.get("pred_seg", [])).tolist())
    )
    handles = [
        Patch(color=np.asarray(layout.PALETTE[c]) / 255.0, label=layout.CLASS_NAMES[c]) for c in present
    ]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 10), fontsize=6, frameon=False)
    fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0.04, right=0.98, top=0.9, bottom=0.12)
    return axes


def figure_size(arrays: dict[str, Any]) -> tuple[float, float]:
    columns = sum(1 for c in COLUMNS if c[1] in arrays)
    h, w = arrays["rgb"].shape[1:3]
    panel_w = 2.2
    panel_h = panel_w * h / w
    k_frames = arrays["rgb"].shape[0]
    return panel_w * (columns + 1.6), max(panel_h * k_frames * 1.25 + 1.2, 4.2)


# ---------------------------------------------------------------------------------------------
# the view
# ---------------------------------------------------------------------------------------------


@dataclass
class ViewResult:
    """Files written and the windows shown (route -> window indices within the route)."""

    out_dir: Path
    pngs: list[Path] = field(default_factory=list)
    gifs: list[Path] = field(default_factory=list)
    windows: dict[str, list[int]] = field(default_factory=dict)


def route_windows(dataset: WindowDataset) -> dict[str, np.ndarray]:
    """Route name -> dataset indices of its windows, in frame order (routes without windows left out)."""
    ix = dataset.index
    return {name: np.flatnonzero(ix.route == r) for r, name in enumerate(ix.routes) if (ix.route == r).any()}


def select_routes(dataset: WindowDataset, routes: list[str] | None, max_routes: int) -> list[str]:
    """The routes to show: the named ones (checked), else the split's first ``max_routes``."""
    split_dir = layout.split_dir(dataset.root, dataset.split)
    available = layout.route_names(dataset.root, dataset.split)
    with_windows = route_windows(dataset)
    if not available:
        raise FileNotFoundError(f"{split_dir}: no routes (expected one folder per route)")
    if routes is None:
        if max_routes < 1:
            raise InputError(f"max_routes={max_routes}: expected >= 1")
        if not with_windows:
            raise InputError(
                f"{split_dir}: no route has a window (every route is too short; see the warnings)"
            )
        return list(with_windows)[:max_routes]
    unknown = [r for r in routes if r not in available]
    if unknown:
        elsewhere = {
            r: s
            for r in unknown
            for s in layout.SPLITS
            if s != dataset.split and r in layout.route_names(dataset.root, s)
        }
        hint = "".join(f"; {r} is in split={s}" for r, s in elsewhere.items())
        raise InputError(
            f"route={','.join(unknown)}: not in {split_dir}; available: {', '.join(available)}{hint}"
        )
    short = {name: n for name, n in dataset.skipped if name in routes}
    if short:
        need = dataset.params.min_frames
        raise InputError(
            "; ".join(
                f"route {r} has no window ({n} frames, one window needs {need})" for r, n in short.items()
            )
        )
    return list(routes)


def default_out_dir(root: str | Path, log_dir: Path | None = None) -> Path:
    """``<paths.log_dir>/view/<dataset name>``."""
    return (
        (log_dir if log_dir is not None else default_root_dir() / "logs") / "view" / Path(root).resolve().name
    )


def view(
    root: str | Path,
    route: list[str] | str | None = None,
    split: str = ViewConfig.split,
    seq: int | None = None,
    windows: Any = ViewConfig.windows,
    ckpt: str | Path | None = None,
    out: str | Path | None = None,
    max_routes: int = ViewConfig.max_routes,
    variant: str | None = None,
    input_size: tuple[int, int] | None = None,
    fps: float = ViewConfig.fps,
    dpi: int = ViewConfig.dpi,
    progress: bool = ViewConfig.progress,
) -> ViewResult:
    """Write a PNG per chosen window and a GIF per route; see the module docstring. ``windows``: a count,
    window indices (a list, or ``"3,17"``) or ``"all"`` (:func:`parse_windows`); the defaults are the
    command's (:class:`ViewConfig`)."""
    from tqdm import tqdm

    spec = parse_windows(windows)
    if fps <= 0 or dpi < 10:
        raise InputError(f"fps={fps}, dpi={dpi}: expected fps > 0 and dpi >= 10")
    routes = [route] if isinstance(route, str) else route
    s = setup(root, split, seq, ckpt, variant, input_size)
    chosen = select_routes(s.dataset, routes, max_routes)
    per_route = route_windows(s.dataset)
    result = ViewResult(Path(out) if out is not None else default_out_dir(root, s.log_dir))
    for name in chosen:
        result.windows[name] = pick_windows(len(per_route[name]), spec, name)
    extent = projector_extent(s.projector)
    bar = tqdm(total=sum(map(len, result.windows.values())), desc="view", unit="window", disable=not progress)
    try:
        for name, picked in result.windows.items():
            folder = result.out_dir / split / name
            folder.mkdir(parents=True, exist_ok=True)
            gif = result.out_dir / split / f"{name}.gif"
            fig, writer = None, PillowWriter(fps=fps)
            for w in picked:
                sample = s.dataset[int(per_route[name][w])]
                pred = predict(s.net, sample) if s.net is not None else None
                arrays = panel_arrays(sample, s.projector, pred)
                if fig is None:
                    fig = plt.figure(figsize=figure_size(arrays), dpi=dpi)
                    writer.setup(fig, str(gif), dpi=dpi)
                draw_window(fig, arrays, extent, window_title(arrays, w, s.net_name))
                png = folder / f"w{w:04d}_{sample['meta']['stem']}.png"
                fig.savefig(png, dpi=dpi)
                writer.grab_frame()
                result.pngs.append(png)
                bar.update(1)
            if fig is not None:
                writer.finish()
                plt.close(fig)
                result.gifs.append(gif)
    finally:
        bar.close()
    return result


@hydra_main("data.view", schema=ViewConfig)
def main(cfg: ViewConfig) -> None:
    if cfg.indices is not None:
        windows: Any = list(cfg.indices)
    else:
        windows = "all" if cfg.windows == 0 else cfg.windows
    result = view(
        cfg.root, route=cfg.route, split=cfg.split, seq=cfg.seq, windows=windows, ckpt=cfg.ckpt, out=cfg.out,
        max_routes=cfg.max_routes, variant=cfg.variant, input_size=parse_size(cfg.size) if cfg.size else None,
        fps=cfg.fps, dpi=cfg.dpi, progress=cfg.progress,
    )  # fmt: skip
    print(f"{len(result.pngs)} window figures and {len(result.gifs)} animations in {result.out_dir}")


if __name__ == "__main__":
    main()
