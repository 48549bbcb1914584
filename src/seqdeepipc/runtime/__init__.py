"""seqdeepipc.runtime: the onboard side. Needs torch and numpy only (no lightning, hydra, mlflow, cv2).

``Navigator.from_artifact(path, route_file)`` loads an exported artifact (``python -m seqdeepipc.export``)
and turns ``step(rgb, xyz_cloud, gnss_fix, speed, stamp)`` into a control vector with diagnostics;
``python -m seqdeepipc.runtime.replay ARTIFACT ROUTE_DIR`` drives it over a recorded route (route files
and PNG frames are read without PyYAML and OpenCV when those are missing: :mod:`.miniyaml`, :mod:`.png`);
``make runtime-check`` proves it in a venv with torch and numpy alone (:mod:`.selfcheck`).
"""

from seqdeepipc.runtime.artifact import Artifact, ArtifactLoadError, load_artifact, read_manifest
from seqdeepipc.runtime.buffer import BufferedFrame, FrameBuffer
from seqdeepipc.runtime.gnss import GnssEstimate, GnssHeading
from seqdeepipc.runtime.navigator import Navigator, read_route_file
from seqdeepipc.runtime.preprocess import FrameError, prepare_frame

__all__ = [
    "Artifact",
    "ArtifactLoadError",
    "BufferedFrame",
    "FrameBuffer",
    "FrameError",
    "GnssEstimate",
    "GnssHeading",
    "Navigator",
    "load_artifact",
    "prepare_frame",
    "read_manifest",
    "read_route_file",
]
