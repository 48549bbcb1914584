"""seqdeepipc.synthetic: a procedural campus that writes the authors' Go2 dataset layout.

A package of its own beside :mod:`seqdeepipc.data`, which reads what it writes (the reader, the windows, the
cache and the checks); it uses the data's format (:mod:`seqdeepipc.data.layout`), the data never uses it.

For development, tests and method comparison; not for weights to put on a real robot.
"""

from seqdeepipc.synthetic.camera import Camera, CameraConfig, CameraPose, mounted_camera_pose
from seqdeepipc.synthetic.campus import CampusConfig, build_campus
from seqdeepipc.synthetic.robot import (
    Gait,
    GaitConfig,
    Go2Kinematics,
    KinematicsConfig,
    RobotState,
    TeleopConfig,
    Teleoperator,
)
from seqdeepipc.synthetic.routes import RouteConfig, RoutePath, make_route
from seqdeepipc.synthetic.scene import Footprint
from seqdeepipc.synthetic.world import (
    Crowd,
    CrowdConfig,
    GroundStrip,
    Lighting,
    LightingConfig,
    Walker,
    World,
)
from seqdeepipc.synthetic.writer import SyntheticConfig, generate, make_route_scene, simulate

__all__ = [
    "Camera",
    "CameraConfig",
    "CameraPose",
    "CampusConfig",
    "Crowd",
    "CrowdConfig",
    "Footprint",
    "Gait",
    "GaitConfig",
    "Go2Kinematics",
    "GroundStrip",
    "KinematicsConfig",
    "Lighting",
    "LightingConfig",
    "RobotState",
    "RouteConfig",
    "RoutePath",
    "SyntheticConfig",
    "TeleopConfig",
    "Teleoperator",
    "Walker",
    "World",
    "build_campus",
    "generate",
    "make_route",
    "make_route_scene",
    "mounted_camera_pose",
    "simulate",
]
