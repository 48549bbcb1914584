"""The segmentation label vocabulary: the classes a seg map holds, a network predicts and a figure draws.

Shared by every layer (the dataset format, the networks, training, the closed loop, the export's manifest),
so it sits below all of them beside ``config`` and ``errors``; numpy only. The dataset format
(:mod:`seqdeepipc.data.layout`) names these ids as the ones its ``camera/seg/map`` PNGs hold.
"""

from __future__ import annotations

import numpy as np

N_CLASSES = 20  # 0 = none, then the 19 Cityscapes classes (trainId + 1)
IGNORE_ID = 255

CLASS_NAMES = (
    "none", "road", "sidewalk", "building", "wall", "fence", "pole", "traffic light", "traffic sign",
    "vegetation", "terrain", "sky", "person", "rider", "car", "truck", "bus", "train", "motorcycle",
    "bicycle",
)  # fmt: skip
# RGB palette, index 0 black then the Cityscapes colours.
PALETTE = (
    (0, 0, 0), (128, 64, 128), (244, 35, 232), (70, 70, 70), (102, 102, 156), (190, 153, 153),
    (153, 153, 153), (250, 170, 30), (220, 220, 0), (107, 142, 35), (152, 251, 152), (70, 130, 180),
    (220, 20, 60), (255, 0, 0), (0, 0, 142), (0, 0, 70), (0, 60, 100), (0, 80, 100), (0, 0, 230),
    (119, 11, 32),
)  # fmt: skip


def class_index(train_id):
    """CLASS_NAMES / PALETTE index of a Cityscapes trainId (scalar or array): trainId + 1, and 0 ("none")
    for ``IGNORE_ID`` (what the synthetic world labels a walkway bin, which Cityscapes has no class for)."""
    t = np.asarray(train_id, dtype=np.int64)
    return np.where(t == IGNORE_ID, 0, t + 1)
