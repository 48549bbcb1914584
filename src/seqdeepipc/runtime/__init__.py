"""seqdeepipc.runtime: the onboard side. Needs torch, numpy, PyYAML and OpenCV (no lightning, hydra, mlflow).

``Navigator.from_artifact(path, route_file)`` loads an exported artifact (``python -m seqdeepipc.export``)
and turns ``step(rgb, xyz_cloud, gnss_fix, speed, stamp)`` into a control vector with diagnostics;
``python -m seqdeepipc.runtime.replay ARTIFACT ROUTE_DIR`` drives it over a recorded route (route files by
PyYAML, PNG frames by OpenCV: :mod:`.files`, which imports them on the first file it reads);
``make runtime-check`` proves it in a venv with that set alone (:mod:`.selfcheck`).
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
