"""A test-only Lightning callback that ends a sweep the way a preempted node does.

Injected with ``+callbacks.kill._target_=helpers.sweep_kill.ExitAtStep '+callbacks.kill.cell=${model.name}-K${seq}-s${seed}'
+callbacks.kill.step=N`` (``tests/`` on PYTHONPATH). It is armed by the environment, not by the
overrides: the sweep records its overrides and a resume replays them, so the resumed job must carry the
same callback and not die again. ``SWEEP_KILL_CELL=<model>-K<k>-s<seed>`` arms it for one cell.
"""

from __future__ import annotations

import os

import lightning as L

ARM_ENV = "SWEEP_KILL_CELL"
EXIT_CODE = 75  # what the sweep process exits with: no Python or Hydra code path returns it


class ExitAtStep(L.Callback):
    """``os._exit`` once ``trainer.global_step`` reaches ``step`` in the armed cell: no exception, no
    ``finally``, no MLflow status update, no tables (the job's run stays RUNNING, its folder half done)."""

    def __init__(self, cell: str, step: int) -> None:
        self.cell, self.step = cell, int(step)

    def on_train_batch_end(self, trainer, *args, **kwargs) -> None:
        if os.environ.get(ARM_ENV) == self.cell and trainer.global_step >= self.step:
            print(f"sweep_kill: {self.cell} ends the process at step {trainer.global_step}", flush=True)
            os._exit(EXIT_CODE)
