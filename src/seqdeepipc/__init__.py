"""seqdeepipc: an experiment framework for end-to-end legged-robot navigation.

Kept light on purpose: importing the package (or ``seqdeepipc.runtime``) must not pull in
lightning, hydra or mlflow, so the onboard runtime needs torch, numpy, PyYAML and OpenCV alone.
"""

__version__ = "0.1.0"


def load(path):
    """Rebuild a trained network from a checkpoint alone (see :func:`seqdeepipc.nets.bundle.load`)."""
    from seqdeepipc.nets.bundle import load as _load

    return _load(path)
