"""seqdeepipc.data.synthetic: a procedural campus that writes the authors' Go2 dataset layout.

For development, tests and method comparison; not for weights to put on a real robot.
"""

from seqdeepipc.data.synthetic.camera import Camera, CameraConfig, CameraPose, mounted_camera_pose
from seqdeepipc.data.synthetic.campus import CampusConfig, build_campus
from seqdeepipc.data.synthetic.robot import (
    Gait,
    GaitConfig,
    Go2Kinematics,
    KinematicsConfig,
    RobotState,
    TeleopConfig,
    Teleoperator,
)
from seqdeepipc.data.synthetic.routes import Route, RouteConfig, make_route
from seqdeepipc.data.synthetic.scene import Footprint
from seqdeepipc.data.synthetic.world import (
    Crowd,
    CrowdConfig,
    GroundStrip,
    Lighting,
    LightingConfig,
    Walker,
    World,
)
from seqdeepipc.data.synthetic.writer import SyntheticConfig, generate, make_route_scene, simulate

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
    "Route",
    "RouteConfig",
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
