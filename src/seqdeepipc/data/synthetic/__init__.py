"""seqdeepipc.data.synthetic: a procedural campus that writes the authors' Go2 dataset layout.

For development, tests and method comparison; not for weights to put on a real robot.
"""

from .camera import Camera, CameraConfig, CameraPose, mounted_camera_pose
from .campus import CampusConfig, build_campus
from .robot import Gait, GaitConfig, Go2Kinematics, KinematicsConfig, RobotState, TeleopConfig, Teleoperator
from .routes import Route, RouteConfig, make_route
from .scene import Footprint
from .world import Crowd, CrowdConfig, GroundStrip, Lighting, LightingConfig, Walker, World
from .writer import SyntheticConfig, generate, make_route_scene, simulate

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
