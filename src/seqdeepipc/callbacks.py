"""Checkpointing that survives ``ckpt_path=last``: a resumed run writes into a new run folder."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import ModelCheckpoint


class BestCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` on a monitored value that keeps its best across a resume into a new folder.

    Lightning restores only ``best_model_path`` when the checkpoint's folder differs, so the first epoch
    after a resume would become the best whatever its score, and the test would differ from an
    uninterrupted run's. Here the earlier best file is copied into the new folder (the earlier run's
    files are never removed) and its score is restored with it.
    """

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        old_dir, old_best = state_dict.get("dirpath"), state_dict.get("best_model_path") or ""
        score = state_dict.get("best_model_score")
        if self.dirpath is None or old_dir == self.dirpath or score is None or not Path(old_best).is_file():
            super().load_state_dict(state_dict)
            return
        copy = Path(self.dirpath) / Path(old_best).name
        copy.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(old_best, copy)
        self.best_model_score = self.kth_value = score
        self.best_model_path = self.kth_best_model_path = str(copy)
        self.best_k_models = {str(copy): score}
