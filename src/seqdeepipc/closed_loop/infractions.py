"""What can go wrong on a walk: collisions (by what was hit), leaving the walkable area, straying off
the route; and the penalty factor each kind costs the closed-loop score.

Collisions use the synthetic world's own footprint test (``World.collides``: the robot's 0.70 x 0.31 m
rectangle against every obstacle reaching below 0.45 m: buildings, walls, fences, poles, tree trunks,
hedges, cars, bicycles, people). The class of what was hit is found by testing the obstacles near the
robot one by one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seqdeepipc.labels import CLASS_NAMES, IGNORE_ID, class_index
from seqdeepipc.synthetic import Footprint, World
from seqdeepipc.synthetic.scene import (
    BICYCLE,
    BUS,
    CAR,
    MOTORCYCLE,
    PERSON,
    RIDER,
    ROAD,
    SIDEWALK,
    TERRAIN,
    TRAIN,
    TRUCK,
    footprint_collides,
)

KINDS = ("collision_person", "collision_vehicle", "collision_static", "off_walkable", "off_route")
# Multiplicative penalty per infraction, after CARLA's driving score (pedestrian 0.50, vehicle 0.60,
# static 0.65); leaving the walkable area and straying off the route end the walk and cost 0.70.
DEFAULT_PENALTIES = {
    "collision_person": 0.50,
    "collision_vehicle": 0.60,
    "collision_static": 0.65,
    "off_walkable": 0.70,
    "off_route": 0.70,
}
VEHICLES = frozenset({CAR, TRUCK, BUS, TRAIN, MOTORCYCLE, BICYCLE})
PEOPLE = frozenset({PERSON, RIDER})
GROUND = {"road": ROAD, "sidewalk": SIDEWALK, "terrain": TERRAIN}
COLLISION_HEIGHT_M = 0.45  # obstacles reaching below this block the body (World.collides default)


@dataclass(frozen=True)
class Infraction:
    """One infraction: its kind (``KINDS``), when and where (world metres) and what (class name / metres)."""

    kind: str
    time_s: float
    x: float
    y: float
    detail: str = ""


def collision_kind(train_id: int) -> str:
    """The penalty kind of hitting an obstacle of Cityscapes trainId ``train_id``."""
    if train_id in PEOPLE:
        return "collision_person"
    if train_id in VEHICLES:
        return "collision_vehicle"
    return "collision_static"


def class_name(train_id: int) -> str:
    """The class name of a trainId; a bin (labelled ``IGNORE_ID``, no Cityscapes class) is "unlabelled"."""
    return "unlabelled" if int(train_id) == IGNORE_ID else CLASS_NAMES[int(class_index(train_id))]


def collided_classes(world: World, fp: Footprint, time=0.0) -> list[int]:
    """TrainIds of the obstacles the footprint meets (empty: no collision)."""
    if not world.collides(fp, time, COLLISION_HEIGHT_M):
        return []
    prims = world.primitives_at(time)
    low = np.nonzero(prims.zmin < COLLISION_HEIGHT_M)[0]
    reach = math.hypot(fp.length, fp.width) / 2
    near = low[prims.select(low).footprint_distance(np.array([[fp.x, fp.y]]))[0] <= reach]
    one = np.zeros(len(prims), dtype=bool)
    hits = []
    for i in near:
        one[:] = False
        one[i] = True
        if footprint_collides(fp, prims.select(one), COLLISION_HEIGHT_M):
            hits.append(int(prims.cls[i]))
    return sorted(set(hits))


def penalty_factor(counts: dict[str, int], penalties: dict[str, float]) -> float:
    """prod_k penalty_k ** n_k over the infraction kinds (1.0 for a clean walk)."""
    factor = 1.0
    for kind, n in counts.items():
        if n:
            if kind not in penalties:
                raise ValueError(
                    f"penalties: no factor for infraction kind {kind!r}; expected keys {list(KINDS)}"
                )
            factor *= float(penalties[kind]) ** int(n)
    return factor


def check_penalties(penalties: dict[str, float]) -> dict[str, float]:
    """Every kind has a factor in (0, 1]."""
    missing = [k for k in KINDS if k not in penalties]
    unknown = [k for k in penalties if k not in KINDS]
    if missing or unknown:
        raise ValueError(f"penalties: missing {missing}, unknown {unknown}; expected exactly {list(KINDS)}")
    bad = {k: v for k, v in penalties.items() if not 0.0 < float(v) <= 1.0}
    if bad:
        raise ValueError(f"penalties: each factor must lie in (0, 1], got {bad}")
    return {k: float(penalties[k]) for k in KINDS}


class WalkableArea:
    """Where the robot may walk: inside the campus bounds, on an allowed ground class, off obstacles."""

    def __init__(
        self,
        world: World,
        bounds: tuple[float, float, float, float] | None,
        ground: tuple[str, ...] = ("road", "sidewalk", "terrain"),
    ) -> None:
        unknown = [g for g in ground if g not in GROUND]
        if unknown or not ground:
            raise ValueError(
                f"walkable_ground: expected a non-empty subset of {sorted(GROUND)}, got {list(ground)}"
            )
        self.world = world
        self.bounds = bounds
        self.classes = frozenset(GROUND[g] for g in ground)

    def why_not(self, x: float, y: float, time=0.0) -> str | None:
        """None where (x, y) is walkable, else the reason."""
        if self.bounds is not None:
            x0, y0, x1, y1 = self.bounds
            if not (x0 <= x <= x1 and y0 <= y <= y1):
                return "outside the campus"
        cls = int(self.world.ground_class(x, y))
        if cls not in self.classes:
            return f"on {class_name(cls)}"
        if not bool(self.world.walkable(x, y, time)):
            return "inside an obstacle"
        return None
