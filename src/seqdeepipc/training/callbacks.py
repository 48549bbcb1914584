"""Checkpointing that survives ``ckpt_path=last``: a resumed run writes into a new run folder."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import ModelCheckpoint


class ResumableCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` that carries its state over when a run resumes into a new folder.

    Lightning restores only ``best_model_path`` when the checkpoint's folder differs (with a warning), so
    the first epoch after a resume would become the best whatever its score, and the test would differ
    from an uninterrupted run's. With a monitor, the earlier best file is copied into the new folder (the
    earlier run's files are never removed) and its score is restored with it. Without one (last.ckpt)
    there is nothing to carry over: the file is rewritten after the next validation.
    """

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        old_dir, old_best = state_dict.get("dirpath"), state_dict.get("best_model_path") or ""
        if self.dirpath is None or old_dir == self.dirpath:
            super().load_state_dict(state_dict)
            return
        score = state_dict.get("best_model_score")
        if self.monitor is None or score is None or not Path(old_best).is_file():
            return
        copy = Path(self.dirpath) / Path(old_best).name
        copy.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(old_best, copy)
        self.best_model_score = self.kth_value = score
        self.best_model_path = self.kth_best_model_path = str(copy)
        self.best_k_models = {str(copy): score}
