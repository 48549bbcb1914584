"""The routes a closed-loop evaluation walks: each route's world, its reference path and route file.

A dataset route is rebuilt exactly as the synthetic generator made it (``make_route_scene`` with the
seed and every number of the ``SyntheticConfig`` stored in ``<root>/dataset.yml``), and its route points
are those the generator wrote (the teleoperator's walk decides where the route ends). Tests build fresh
worlds from a seed the same way, without a dataset on disk.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seqdeepipc.data import layout
from seqdeepipc.errors import InputError
from seqdeepipc.synthetic import (
    Camera,
    RoutePath,
    SyntheticConfig,
    World,
    make_route_scene,
    simulate,
)
from seqdeepipc.synthetic.realism import RealismConfig
from seqdeepipc.synthetic.sensors import LocalTangentPlane
from seqdeepipc.synthetic.writer import GENERATOR, GENERATOR_NAMES, RouteScene, route_points

# The route points of a rebuilt route must equal the dataset's to this many degrees (~1 mm).
ROUTE_POINT_TOLERANCE_DEG = 1e-8


@dataclass
class Scenario:
    """One route to walk.

    ``route``: the reference path in world metres (x east, y north), start to goal, the planned route up
    to where the generator's teleoperator stopped; ``route_latlon``: the route points the policy is given
    (goal last), as in the route file; ``bounds``: (x0, y0, x1, y1) of the built campus (None: unbounded).
    """

    name: str
    split: str
    index: int
    world: World
    route: RoutePath
    route_latlon: tuple[list[float], list[float]]
    plane: LocalTangentPlane
    config: SyntheticConfig
    camera: Camera
    bounds: tuple[float, float, float, float] | None = None
    route_file: Path | None = None

    @property
    def goal(self) -> np.ndarray:
        return self.route.points[-1]

    @property
    def route_points_xy(self) -> np.ndarray:
        """The route points in world metres (R x 2, goal last)."""
        east, north = self.plane.to_east_north(
            np.asarray(self.route_latlon[0]), np.asarray(self.route_latlon[1])
        )
        return np.stack([np.atleast_1d(east), np.atleast_1d(north)], -1)

    def write_route_file(self, folder: str | Path) -> Path:
        """Write the authors' route file for this route under ``folder/<name>/`` (the dataset layout)."""
        route_dir = Path(folder) / self.name
        route_dir.mkdir(parents=True, exist_ok=True)
        layout.write_routepoints(route_dir, *self.route_latlon)
        self.route_file = layout.routepoint_file(route_dir)
        return self.route_file


# -------------------------------------------------------------------------------------------- config
def _tuples(value: Any) -> Any:
    """YAML lists back to the tuples the frozen dataclasses hold."""
    if isinstance(value, (list, tuple)):
        return tuple(_tuples(v) for v in value)
    return value


def dataclass_from_dict(cls: type, data: Mapping[str, Any], where: str):
    """Rebuild a (nested) frozen config dataclass from its ``dataclasses.asdict`` form.

    Unknown fields are refused with their dotted name; missing ones keep their defaults.
    """
    if not isinstance(data, Mapping):
        raise InputError(f"{where}: expected a mapping for {cls.__name__}, got {type(data).__name__}")
    defaults = cls()
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise InputError(
            f"{where}: unknown field(s) {unknown} for {cls.__name__}; expected some of {sorted(names)}"
        )
    kwargs = {}
    for name, value in data.items():
        default = getattr(defaults, name)
        if dataclasses.is_dataclass(default):
            kwargs[name] = dataclass_from_dict(type(default), value, f"{where}.{name}")
        elif isinstance(default, tuple):
            kwargs[name] = _tuples(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def with_camera_size(cfg: SyntheticConfig, size: tuple[int, int] | None) -> SyntheticConfig:
    """``cfg`` with the camera resized to ``size`` = (width, height); None keeps it."""
    if size is None:
        return cfg
    if len(size) != 2:
        raise InputError(f"render size must be (width, height), got {size}")
    camera = dataclasses.replace(cfg.camera, width=int(size[0]), height=int(size[1]))
    return dataclasses.replace(cfg, camera=camera)


# ------------------------------------------------------------------------------------------ scenarios
def campus_bounds(scene: RouteScene, cfg: SyntheticConfig) -> tuple[float, float, float, float]:
    """The area the campus builder filled: the planned route's bounding box grown by the campus margin."""
    pts = scene.route.points
    m = float(cfg.campus.margin_m)
    return (
        float(pts[:, 0].min() - m),
        float(pts[:, 1].min() - m),
        float(pts[:, 0].max() + m),
        float(pts[:, 1].max() + m),
    )


def scenario_from_scene(scene: RouteScene, frames: int, cfg: SyntheticConfig) -> Scenario:
    """The route the generator wrote for ``scene`` (its walk of ``frames`` frames sets the goal)."""
    lats, lons, walked = route_points(scene, simulate(scene, frames, cfg))
    return Scenario(
        name=scene.name,
        split=scene.split,
        index=scene.index,
        world=scene.world,
        route=walked,
        route_latlon=(lats, lons),
        plane=scene.plane,
        config=cfg,
        camera=Camera(cfg.camera),
        bounds=campus_bounds(scene, cfg),
    )


def scenario_from_world(
    world: World,
    points,
    name: str = "custom",
    config: SyntheticConfig | None = None,
    origin_latlon: tuple[float, float] = (34.70, 137.41),
    bounds: tuple[float, float, float, float] | None = None,
    split: str = "test",
    index: int = 0,
) -> Scenario:
    """A hand-made route through a hand-made world: ``points`` (N x 2 world metres) is the route polyline,
    start first; its turns and goal are the route points (a test scene, a demonstration)."""
    cfg = config or SyntheticConfig()
    route = RoutePath(np.asarray(points, dtype=float))
    plane = LocalTangentPlane(*origin_latlon)
    lats, lons = plane.to_latlon(route.points[1:, 0], route.points[1:, 1])
    return Scenario(
        name=name,
        split=split,
        index=index,
        world=world,
        route=route,
        route_latlon=([float(v) for v in np.atleast_1d(lats)], [float(v) for v in np.atleast_1d(lons)]),
        plane=plane,
        config=cfg,
        camera=Camera(cfg.camera),
        bounds=bounds,
    )


def fresh_scenarios(
    seed: int, split: str, routes: int, frames: int, config: SyntheticConfig | None = None
) -> list[Scenario]:
    """``routes`` routes of ``split`` built from ``seed`` as ``generate`` builds them (nothing on disk)."""
    cfg = config or SyntheticConfig()
    if split not in layout.SPLITS:
        raise InputError(f"routes must be one of {layout.SPLITS}, got {split!r}")
    if routes < 1 or frames < 1:
        raise InputError(
            f"need at least one route of at least one frame, got routes={routes}, frames={frames}"
        )
    return [
        scenario_from_scene(make_route_scene(seed, split, i, frames, cfg), frames, cfg) for i in range(routes)
    ]


def dataset_config(root: str | Path) -> tuple[dict, SyntheticConfig]:
    """``(dataset.yml as read, the SyntheticConfig that rebuilds its worlds)`` of a synthetic dataset;
    refuses a dataset without metadata, another generator's, or one missing the fields a rebuild needs."""
    meta_path = Path(root) / layout.METADATA_FILE
    if not meta_path.is_file():
        raise FileNotFoundError(
            f"{meta_path}: no dataset metadata; closed-loop evaluation rebuilds the synthetic worlds from it "
            "(write a dataset with `make data`, or pass fresh.seed=<int> to build fresh worlds)"
        )
    meta = layout.read_metadata(root)
    if meta.get("generator") not in GENERATOR_NAMES:
        raise InputError(
            f"{meta_path}: field generator is {meta.get('generator')!r}; closed-loop evaluation needs a "
            f"dataset written by {GENERATOR} (the real recordings have no world to walk in)"
        )
    for key in ("seed", "frames_per_route", "config", "routes"):
        if key not in meta:
            raise InputError(f"{meta_path}: field {key!r} missing")
    cfg = dataclass_from_dict(SyntheticConfig, meta["config"], f"{meta_path}: config")
    if "realism" not in meta["config"]:  # generator version 1: written before the realism options
        cfg = dataclasses.replace(cfg, realism=RealismConfig.version1())
    return meta, cfg


def dataset_scenarios(
    root: str | Path, split: str, render_size: tuple[int, int] | None = None
) -> list[Scenario]:
    """Every route of ``split`` of the synthetic dataset at ``root``, rebuilt from its ``dataset.yml``.

    The rebuilt route points are checked against the route file on disk, so a dataset written by a
    different generator version or config is refused instead of evaluated on the wrong world.
    """
    root = Path(root)
    meta_path = root / layout.METADATA_FILE
    meta, cfg = dataset_config(root)
    if split not in layout.SPLITS:
        raise InputError(f"routes must be one of {layout.SPLITS}, got {split!r}")
    names = list((meta["routes"] or {}).get(split) or [])
    if not names:
        raise InputError(f"{meta_path}: field routes.{split} lists no routes")
    cfg = with_camera_size(cfg, render_size)
    seed, frames = int(meta["seed"]), int(meta["frames_per_route"])
    out = []
    for index, name in enumerate(names):
        scene = make_route_scene(seed, split, index, frames, cfg)
        if scene.name != name:
            raise InputError(
                f"{meta_path}: routes.{split}[{index}] is {name!r} but the config rebuilds {scene.name!r}"
            )
        scenario = scenario_from_scene(scene, frames, cfg)
        route_dir = layout.split_dir(root, split) / name
        if layout.routepoint_file(route_dir).is_file():
            lats, lons = layout.read_routepoints(route_dir)
            ours = np.array(scenario.route_latlon)
            if (
                ours.shape != (2, len(lats))
                or np.abs(ours - np.array([lats, lons])).max() > ROUTE_POINT_TOLERANCE_DEG
            ):
                raise InputError(
                    f"{layout.routepoint_file(route_dir)}: the route points differ from those rebuilt from "
                    f"{meta_path} (another generator version or config?); regenerate the dataset"
                )
            scenario.route_file = layout.routepoint_file(route_dir)
        out.append(scenario)
    return out
