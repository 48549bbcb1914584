"""The onboard navigator: sensor messages in, a control vector out, every step.

``Navigator.from_artifact(path, route_file)`` loads an exported artifact and the route's lat/lon list;
``step(rgb, xyz_cloud, gnss_fix, speed, stamp)`` then

1. derives the GNSS heading and speed (:mod:`.gnss`), advances the route tracker
   (:class:`seqdeepipc.navigation.geo.RouteTracker`) and infers the command (:func:`seqdeepipc.navigation.geo.infer_command`),
   with the trained data's constants and thresholds (manifest ``navigation``);
2. resizes and converts the frame as the data module does (:mod:`.preprocess`), encodes it once with
   the network's ``encode_frame`` and buffers the features (:mod:`.buffer`);
3. runs the network's ``decide`` on the K buffered frames at the trained spacing and the controller
   (:class:`seqdeepipc.navigation.control.ControlPolicy`: PID + blend, state kept across steps).

Either artifact runs: the full one (every output) or a drive one (``heads=drive``: without the
decoders that feed only a training loss); the controller reads ``waypoints`` and ``control`` only, which
both hold alike (``diagnostics["heads"]`` says which one drives).

Whenever an input is unusable it returns a zero command and says why (``diagnostics["fallback"]``):
``stamp_not_increasing``, ``no_route``, ``goal_reached``, ``invalid_frame``, ``no_gnss_fix``,
``gnss_stale``, ``no_heading``, ``invalid_speed``, ``no_speed``, ``warming_up``, ``buffer_filling``. Until
``warmup_s`` after the first step (the time of the first window of a route in training,
``bearing_gap + (K-1) * seq_gap`` frames) it does not engage, so a replay steps the PID on exactly the
frames the offline evaluation does. During a fallback the PID is not stepped.

Torch, numpy and ``seqdeepipc.navigation.geo`` / ``seqdeepipc.navigation.control``; a ``.yml`` route file is read with
PyYAML (:func:`.files.read_yaml_file`), a ``.json`` one with the standard library.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from seqdeepipc.errors import InputError
from seqdeepipc.navigation import geo
from seqdeepipc.navigation.control import ControlPolicy, pid_constants
from seqdeepipc.runtime.artifact import Artifact, load_artifact
from seqdeepipc.runtime.buffer import FrameBuffer
from seqdeepipc.runtime.files import read_yaml_file
from seqdeepipc.runtime.gnss import MIN_BASELINE_M, GnssHeading
from seqdeepipc.runtime.preprocess import FrameError, prepare_frame

KMH_PER_MPS = geo.KMH_PER_MPS


# ------------------------------------------------------------------------------------------ route file
def route_file_path(route: str | Path) -> Path:
    """A route folder's ``<route>_routepoint_list.yml`` (the dataset layout), or the file given."""
    route = Path(route)
    return route / f"{route.name}_routepoint_list.yml" if route.is_dir() else route


def read_route_file(route: str | Path) -> tuple[list[float], list[float]]:
    """Route points (lats, lons), goal last, from the authors' route file (``.yml`` or the same as
    ``.json``): ``route_point: {latitude: [..], longitude: [..]}`` + ``last_point: {latitude, longitude}``.
    A plain ``{latitude: [..], longitude: [..]}`` (goal last) is accepted too."""
    path = route_file_path(route)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no route file (expected the route's routepoint_list.yml or a .json)"
        )
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(f"{path}: not valid JSON ({e})") from None
    else:
        data = read_yaml_file(path)
    if not isinstance(data, dict):
        raise InputError(
            f"{path}: expected a mapping with route_point and last_point, got {type(data).__name__}"
        )
    try:
        if "route_point" in data or "last_point" in data:
            rp = data.get("route_point") or {}
            lats = [float(v) for v in (rp.get("latitude") or [])]
            lons = [float(v) for v in (rp.get("longitude") or [])]
            lats.append(float(data["last_point"]["latitude"]))
            lons.append(float(data["last_point"]["longitude"]))
        else:
            lats = [float(v) for v in data["latitude"]]
            lons = [float(v) for v in data["longitude"]]
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        raise InputError(
            f"{path}: field {e} missing or malformed; "
            "expected route_point: {latitude: [..], longitude: [..]} "
            "and last_point: {latitude: .., longitude: ..}"
        ) from None
    if len(lats) != len(lons) or not lats:
        raise InputError(
            f"{path}: {len(lats)} latitudes and {len(lons)} longitudes; expected equal, non-zero counts"
        )
    if not all(math.isfinite(v) for v in lats + lons):
        raise InputError(f"{path}: route points must be finite degrees")
    return lats, lons


def speed_in_trained_unit(speed_mps: float, unit: str, bearing_gap: int) -> float:
    """The speed as the training data gave it: ``"mps"`` as is; ``"authors_kmh_x25"`` the released loader's
    ``distance * hz * gap * 3.6`` = m/s * gap^2 * 3.6 (see :func:`seqdeepipc.navigation.geo.speed_from_fixes`)."""
    if unit == "mps":
        return float(speed_mps)
    if unit == "authors_kmh_x25":
        return float(speed_mps) * bearing_gap * bearing_gap * KMH_PER_MPS
    raise ValueError(f"speed unit {unit!r} unknown; expected 'mps' or 'authors_kmh_x25'")


# ------------------------------------------------------------------------------------------- navigator
class Navigator:
    """Turns sensor messages into controls with an exported network (see the module docstring).

    Args:
        artifact: a loaded :class:`~seqdeepipc.runtime.artifact.Artifact`.
        route: (lats, lons) of the route points, goal last; None = no route yet (:meth:`set_route`).
        min_baseline_m: GNSS baselines below this hold the previous bearing.
        stale_after_s: a fix older than this stops the robot (default: 3 frame periods, at least 1 s).
        goal_radius_m: within this of the goal, the route is complete (default: the trained ``rp_close``).
        warmup_s: time after the first step before engaging (default: the manifest's ``warmup_s``).
        device: where the network runs (the controller runs on the CPU).
        jit_optimize: let TorchScript's profiling executor optimise the graph after its first calls. Off
            by default: no multi-second stalls on the first frames, and every frame runs the same
            (unfused) kernels, so cached features equal a re-encoding bit for bit on any device.
    """

    def __init__(
        self,
        artifact: Artifact,
        route: tuple[Sequence[float], Sequence[float]] | None = None,
        *,
        min_baseline_m: float = MIN_BASELINE_M,
        stale_after_s: float | None = None,
        goal_radius_m: float | None = None,
        warmup_s: float | None = None,
        device: str | torch.device = "cpu",
        jit_optimize: bool = False,
    ) -> None:
        m = artifact.manifest
        self.jit_optimize = bool(jit_optimize)
        self.artifact = artifact
        self.manifest = m
        self.device = torch.device(device)
        self.module = artifact.module.to(self.device)
        timing, nav, ctrl = m["timing"], m["navigation"], m["control"]
        self.seq_len = int(m["seq_len"])
        self.frame_period_s = float(timing["frame_period_s"])
        self.tolerance_s = 0.5 * self.frame_period_s
        self.input_size = artifact.input_size
        self.invalid_points = m["input"]["points"]["invalid_points"]
        self.depth_range_m = float(m["input"]["depth"]["depth_range_m"])
        self.speed_unit = m["input"]["speed"]["unit"]
        self.speed_dim = int(m["input"]["speed"]["dim"])
        self.bearing_gap = int(timing["bearing_gap"])
        keys = set(m["input_keys"])
        self.reads_cloud = bool({"points", "depth"} & keys)
        self.constants = nav["geo_constants"]
        self.rp_close = float(nav["rp_close"])
        self.tau1, self.tau2 = float(nav["tau1"]), float(nav["tau2"])
        self.command_priority = nav["command_priority"]
        self.goal_radius_m = self.rp_close if goal_radius_m is None else float(goal_radius_m)
        self.warmup_s = float(timing["warmup_s"] if warmup_s is None else warmup_s)
        self.pid_reset_per_route = bool(ctrl["pid_reset_per_route"])
        if ctrl.get("controller") is None or self.speed_dim != 1:
            raise InputError(
                f"{artifact.path}: model {m['model']} has no legged-robot control mapping "
                f"(control dim {ctrl.get('dim')}, speed dim {self.speed_dim}); "
                "the runtime drives (x, y, theta) "
                "or (lx, ly, rx, ry) networks"
            )
        self.policy = ControlPolicy(
            variant=ctrl["blend_policy"],
            control_dim=int(ctrl["dim"]),
            controller=ctrl["controller"],
            turn_sign=float(ctrl["turn_sign"]),
            eps=float(ctrl["blend"]["eps"]),
            w_pid_lat=float(ctrl["blend"]["w_pid_lat"]),
            w_pid_lon=float(ctrl["blend"]["w_pid_lon"]),
        ).eval()
        self._check_pid_constants(ctrl)
        self.control_dim = int(ctrl["dim"])
        self.heads = artifact.heads
        needed = {"blend": ["waypoints", "control"], "pid_only": ["waypoints"], "mlp_only": ["control"]}
        needed = needed.get(ctrl["controller"], [])
        lacking = [k for k in needed if artifact.outputs and k not in artifact.outputs]
        if lacking:
            raise InputError(
                f"{artifact.path}: the {self.heads} artifact's outputs {artifact.outputs} lack {lacking}, "
                f"which its controller {ctrl['controller']!r} reads; export it again"
            )
        self.needs_speed = self.policy.uses_pid or "speed" in keys
        self.buffer = FrameBuffer(self.seq_len, float(timing["seq_gap_s"]), self.tolerance_s)
        self.gnss = GnssHeading(
            bearing_gap_s=float(timing["bearing_gap_s"]),
            tolerance_s=self.tolerance_s,
            min_baseline_m=min_baseline_m,
            stale_after_s=max(1.0, 3.0 * self.frame_period_s)
            if stale_after_s is None
            else float(stale_after_s),
            constants=self.constants,
        )
        self.tracker: geo.RouteTracker | None = None
        self.encodes = 0
        self.reset()
        if route is not None:
            self.set_route(*route)

    @classmethod
    def from_artifact(
        cls, path: str | Path, route_file: str | Path | None = None, **kwargs: Any
    ) -> Navigator:
        """Load the artifact at ``path`` (folder, ``.ts`` or manifest) and the route file (or folder)."""
        artifact = load_artifact(path, map_location=kwargs.get("device", "cpu"))
        route = None if route_file is None else read_route_file(route_file)
        return cls(artifact, route, **kwargs)

    def _check_pid_constants(self, ctrl: dict[str, Any]) -> None:
        # the sign is the variant's, set from the manifest itself: the constants are what must agree
        here = {k: v for k, v in pid_constants(self.policy.pid).items() if k != "turn_sign"}
        exported = {k: ctrl["pid"][k] for k in here}
        if exported != here:
            raise InputError(
                f"{self.artifact.path}: the artifact's PID constants {exported} differ from this runtime's "
                f"seqdeepipc.navigation.control {here}; use the seqdeepipc version the artifact was exported with"
            )

    # ------------------------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start afresh: empty buffer, no fixes, PID zeroed, route from its first point."""
        self.buffer.clear()
        self.gnss.reset()
        self.policy.reset()
        if self.tracker is not None:
            self.tracker.reset()
        self._first_stamp: float | None = None
        self._last_stamp: float | None = None
        self._route_points: tuple[np.ndarray, np.ndarray] | None = None
        self._route_complete = False

    def set_route(self, lats: Sequence[float], lons: Sequence[float]) -> None:
        """Follow a new route (goal last). The PID restarts when the trained protocol resets it per route."""
        self.tracker = geo.RouteTracker(lats, lons, self.rp_close, self.constants, "paper")
        self._route_points = None
        self._route_complete = False
        if self.pid_reset_per_route:
            self.policy.reset()

    # ------------------------------------------------------------------------------------- step
    def _encode(self, rgb: np.ndarray, xyz_cloud: np.ndarray | None) -> dict[str, torch.Tensor]:
        if self.reads_cloud and xyz_cloud is None:
            raise FrameError("xyz_cloud missing; the network reads the point cloud")
        rgb_t, points, depth = prepare_frame(
            rgb,
            xyz_cloud if self.reads_cloud else None,
            self.input_size,
            self.invalid_points,
            self.depth_range_m,
        )
        with torch.no_grad(), torch.jit.optimized_execution(self.jit_optimize):
            features = self.module.encode_frame(
                rgb_t.to(self.device), points.to(self.device), depth.to(self.device)
            )
        self.encodes += 1
        return features

    def _zero(self, reasons: list[str], diag: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
        diag["fallback"] = reasons[0].split(":")[0]
        diag["reasons"] = reasons
        return np.zeros(self.control_dim, dtype=np.float32), diag

    def step(
        self,
        rgb: np.ndarray,
        xyz_cloud: np.ndarray | None,
        gnss_fix: tuple[float, float] | None,
        speed: float | None,
        stamp: float,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """One control step.

        Args:
            rgb: H x W x 3 uint8 RGB, at the raw or the input size.
            xyz_cloud: H x W x 3 float ZED cloud (x forward, y left, z up; metres), or None for a
                network that reads no cloud.
            gnss_fix: (lat, lon) degrees of a new fix, or None (no fix this step).
            speed: measured speed in m/s, or None to use the GNSS-derived speed (as in training).
            stamp: seconds, strictly increasing.

        Returns:
            (control, diagnostics): control is a float32 array of the manifest's control channels
            (zeros on a fallback); diagnostics says what was used and, on a fallback, why.
        """
        diag: dict[str, Any] = {
            "stamp": stamp,
            "fallback": None,
            "reasons": [],
            "encoded": False,
            "heads": self.heads,
        }
        stamp = float(stamp)
        if not math.isfinite(stamp) or (self._last_stamp is not None and stamp <= self._last_stamp):
            return self._zero([f"stamp_not_increasing: {stamp} after {self._last_stamp}"], diag)
        self._last_stamp = stamp
        if self._first_stamp is None:
            self._first_stamp = stamp
        reasons: list[str] = []

        est = self.gnss.update(stamp, gnss_fix)
        diag.update(
            gnss_dropout=est.dropout,
            fix_age_s=est.fix_age_s,
            baseline_m=est.baseline_m,
            bearing_fresh=est.bearing_fresh,
            lat=est.lat,
            lon=est.lon,
            bearing_deg=None if est.bearing is None else math.degrees(est.bearing),
        )
        if self.tracker is not None and not est.dropout:
            rp1, rp2 = self.tracker.update(est.lat, est.lon, 0.0 if est.bearing is None else est.bearing)
            self._route_points = None if est.bearing is None else (rp1, rp2)
            last = self.tracker.lats.size - 1
            if self.tracker.index == last:
                goal = float(
                    geo.distance_m(
                        est.lat, est.lon, self.tracker.lats[last], self.tracker.lons[last], self.constants
                    )
                )
                diag["goal_distance_m"] = goal
                self._route_complete = self._route_complete or goal < self.goal_radius_m

        try:
            features = self._encode(rgb, xyz_cloud)
            self.buffer.push(stamp, features)
            diag["encoded"] = True
        except FrameError as e:
            reasons.append(f"invalid_frame: {e}")
        diag["encodes"] = self.encodes

        if self.tracker is None:
            reasons.insert(0, "no_route: no route points loaded (Navigator.set_route)")
        elif self._route_complete:
            reasons.insert(0, f"goal_reached: within {self.goal_radius_m} m of the goal")
        if est.lat is None:
            reasons.append("no_gnss_fix: no fix received yet")
        elif est.stale:
            reasons.append(
                f"gnss_stale: last fix {est.fix_age_s:.2f} s old (limit {self.gnss.stale_after_s} s)"
            )
        elif est.bearing is None or self._route_points is None:
            reasons.append(
                f"no_heading: no GNSS baseline of >= {self.gnss.min_baseline_m} m over the trained gap yet"
            )
        if speed is not None:
            v_mps = float(speed)
            if not math.isfinite(v_mps):
                reasons.append(f"invalid_speed: {speed}")
        else:
            v_mps = est.speed_mps
            if v_mps is None and self.needs_speed:
                reasons.append("no_speed: no measured speed and no GNSS speed yet")
            v_mps = 0.0 if v_mps is None else v_mps
        if stamp - self._first_stamp < self.warmup_s - self.tolerance_s:
            reasons.append(f"warming_up: {stamp - self._first_stamp:.2f} of {self.warmup_s:.2f} s")
        frames = self.buffer.select(stamp) if not reasons else None
        if not reasons and frames is None:
            reasons.append(f"buffer_filling: {len(self.buffer)} frames, no frame near each of the K stamps")
        if reasons:
            return self._zero(reasons, diag)

        rp1, rp2 = self._route_points
        command = int(geo.infer_command(rp1[0], rp2[0], self.tau1, self.tau2, self.command_priority))
        speed_value = speed_in_trained_unit(v_mps, self.speed_unit, self.bearing_gap)
        route_points = torch.from_numpy(np.stack([rp1, rp2]).astype(np.float32))[None]
        speed_t = torch.tensor([[speed_value]], dtype=torch.float32)
        with torch.no_grad(), torch.jit.optimized_execution(self.jit_optimize):
            out = self.module.decide(
                [f.features for f in frames],
                route_points.to(self.device),
                speed_t.to(self.device),
                torch.tensor([command], dtype=torch.int64, device=self.device),
            )
            waypoints = out["waypoints"].cpu() if "waypoints" in out else None
            mlp = out["control"].cpu() if "control" in out else None
            u, terms = self.policy.step(waypoints, mlp, speed_t[:, 0])
        diag.update(
            command=command,
            route_points=[rp1.tolist(), rp2.tolist()],
            speed=speed_value,
            frames_used=[f.stamp for f in frames],
            branch=int(terms["branch"][0]),
            outputs={k: v.cpu() for k, v in out.items()},
        )
        for key in ("u_mlp", "u_pid"):
            if key in terms:
                diag[key] = terms[key][0].numpy().copy()
        return u[0].numpy().astype(np.float32), diag
