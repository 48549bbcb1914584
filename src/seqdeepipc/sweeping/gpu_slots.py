"""Several sweep jobs per GPU, one GPU per job: the device assignment behind ``hydra/launcher=gpus``.

``conf/hydra/launcher/gpus.yaml`` runs the jobs with the joblib launcher in ``gpus x jobs_per_gpu``
worker processes (``n_jobs`` comes from :func:`gpu_jobs`) and registers :class:`GpuSlots` as a Hydra
callback:

- ``on_multirun_start`` (the launching process): the GPUs to use, given (``gpus=N``) or detected
  (``CUDA_VISIBLE_DEVICES``, else ``torch.cuda.device_count()``, which asks NVML and creates no CUDA
  context), exported as ``SEQDEEPIPC_GPU_DEVICES`` for the workers.
- ``on_job_start`` (in the worker, before the job touches CUDA): the worker claims one of the
  ``gpus x jobs_per_gpu`` slots, a lock file under ``<sweep dir>/.gpu_slots/`` held for the worker's life,
  and sets ``CUDA_VISIBLE_DEVICES`` to the slot's GPU (slot ``s`` -> GPU ``s mod gpus``). The job's trainer
  (``trainer.devices=1``) then sees that GPU as ``cuda:0``.

A slot belongs to a process, not to a job number: joblib hands the next job to whichever worker is free,
so a job that finishes early frees exactly its own GPU's share and the load stays even whatever the jobs'
lengths. A worker that dies releases its lock with it.
"""

from __future__ import annotations

import fcntl
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

DEVICES_ENV = "SEQDEEPIPC_GPU_DEVICES"  # the launching process's GPU list, for the workers
SLOT_DIR = ".gpu_slots"
log = logging.getLogger(__name__)


def visible_devices(environ: dict | None = None) -> list[str] | None:
    """The entries of ``CUDA_VISIBLE_DEVICES`` (ids or UUIDs); None when it is unset. CUDA stops at the
    first invalid entry, so ``-1`` (or an empty value) hides everything after it."""
    value = (os.environ if environ is None else environ).get("CUDA_VISIBLE_DEVICES")
    if value is None:
        return None
    devices = []
    for entry in (e.strip() for e in value.split(",")):
        if not entry or entry.startswith("-"):
            break
        devices.append(entry)
    return devices


def detect_devices(environ: dict | None = None) -> list[str]:
    """The GPUs this process may use, as ``CUDA_VISIBLE_DEVICES`` entries (``["0", "1"]`` when it is unset)."""
    visible = visible_devices(environ)
    if visible is not None:
        return visible
    import torch

    return [str(i) for i in range(torch.cuda.device_count())]


def device_list(gpus: int | None, environ: dict | None = None) -> list[str]:
    """The GPUs a sweep spreads its jobs over: the first ``gpus`` of those found, or all of them.

    Found = ``SEQDEEPIPC_GPU_DEVICES`` in a worker (the launching process's choice), else
    :func:`detect_devices`. ``gpus`` on a machine where none is found is taken as given, so the
    assignment runs (and is tested) on a CPU; more than are found is refused otherwise.
    """
    environ = os.environ if environ is None else environ
    inherited = environ.get(DEVICES_ENV)
    found = inherited.split(",") if inherited else detect_devices(environ)
    if gpus is None:
        if not found:
            raise ValueError(
                "hydra/launcher=gpus: no GPU found (CUDA_VISIBLE_DEVICES unset or empty and "
                "torch.cuda.device_count() = 0); give the count with hydra.callbacks.gpus.gpus=N "
                "(python -m seqdeepipc.sweep gpus=N) or use hydra/launcher=parallel"
            )
        return found
    count = _positive_int(gpus, "hydra.callbacks.gpus.gpus")
    if count <= len(found):
        return found[:count]
    if found:
        if inherited:
            where = DEVICES_ENV
        elif "CUDA_VISIBLE_DEVICES" in environ:
            where = f"CUDA_VISIBLE_DEVICES={environ['CUDA_VISIBLE_DEVICES']!r}"
        else:
            where = "torch.cuda.device_count()"
        raise ValueError(f"hydra.callbacks.gpus.gpus={count}, but only {len(found)} GPU(s) found ({where})")
    return [str(i) for i in range(count)]


def gpu_jobs(jobs_per_gpu, gpus=None) -> int:
    """``n_jobs`` of the joblib launcher: GPUs x jobs per GPU (the resolver ``${gpu_jobs:...}``)."""
    return len(device_list(gpus)) * _positive_int(jobs_per_gpu, "hydra.callbacks.gpus.jobs_per_gpu")


def _positive_int(value, name: str) -> int:
    try:
        number = int(value)
    except (TypeError, ValueError):
        number = 0
    if number < 1 or str(value).strip() != str(number):
        raise ValueError(f"{name}={value!r}: expected a positive integer")
    return number


@dataclass
class Claim:
    """A slot this process holds: the lock file stays open (and locked) until the process ends."""

    lock_dir: Path
    slot: int
    fd: int


_HELD: Claim | None = None  # one claim per worker process


def claim_slot(lock_dir: Path, n_slots: int, wait_s: float = 600.0, poll_s: float = 0.2) -> int:
    """The first free slot in ``0 .. n_slots - 1`` (an exclusive ``flock`` on ``<lock_dir>/<slot>.lock``),
    kept for this process's life; a process that already holds one in ``lock_dir`` keeps it.

    All slots busy happens only while a dying worker is being replaced; after ``wait_s`` it is an error.
    """
    global _HELD
    lock_dir = Path(lock_dir).resolve()
    if _HELD is not None:
        if _HELD.lock_dir == lock_dir and _HELD.slot < n_slots:
            return _HELD.slot
        release_slot()
    lock_dir.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + wait_s
    while True:
        for slot in range(n_slots):
            fd = os.open(lock_dir / f"{slot}.lock", os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())  # who holds it, for a person looking
            _HELD = Claim(lock_dir, slot, fd)
            return slot
        if time.monotonic() > deadline:
            raise RuntimeError(
                f"no free GPU slot among {n_slots} in {lock_dir} after {wait_s:.0f} s: more worker processes "
                "than gpus x jobs_per_gpu (is hydra.launcher.n_jobs overridden?)"
            )
        time.sleep(poll_s)


def slot_device(slot: int, devices: list[str]) -> str:
    """Slot ``s`` runs on GPU ``s mod len(devices)``: the first workers spread over the GPUs before any
    GPU gets a second job."""
    return devices[slot % len(devices)]


def release_slot() -> None:
    """Give this process's slot back (a worker's slot is otherwise released when it exits)."""
    global _HELD
    if _HELD is not None:
        os.close(_HELD.fd)  # closing the descriptor drops the flock
        _HELD = None


class GpuSlots(Callback):
    """Assign each sweep job a GPU (see the module docstring).

    Args:
        jobs_per_gpu: jobs sharing one GPU at a time.
        gpus: how many GPUs to use; None = every visible one.
        threads_per_job: torch CPU threads per job; None = the machine's cores / concurrent jobs.
        wait_s: how long a worker waits for a free slot before giving up.
    """

    def __init__(
        self, jobs_per_gpu: int = 2, gpus: int | None = None, threads_per_job: int | None = None,
        wait_s: float = 600.0,
    ) -> None:  # fmt: skip
        self.jobs_per_gpu = _positive_int(jobs_per_gpu, "hydra.callbacks.gpus.jobs_per_gpu")
        self.gpus = None if gpus is None else _positive_int(gpus, "hydra.callbacks.gpus.gpus")
        self.threads_per_job = (
            None if threads_per_job is None else _positive_int(threads_per_job, "threads_per_job")
        )
        self.wait_s = float(wait_s)
        self.devices: list[str] | None = None  # decided in the launching process, pickled to the workers

    # Hydra turns an exception raised in a callback into a warning and goes on (a job would then train on
    # whatever GPU it sees): every failure here is a SystemExit, which ends the sweep instead.
    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        check_single_device(config)
        try:
            self.devices = devices = device_list(self.gpus)
        except ValueError as err:
            raise SystemExit(str(err)) from None
        os.environ[DEVICES_ENV] = ",".join(devices)  # also for workers that do not get this object
        print(
            f"hydra/launcher=gpus: {len(devices)} GPU(s) [{', '.join(devices)}] x {self.jobs_per_gpu} job(s) "
            f"each = {len(devices) * self.jobs_per_gpu} concurrent jobs",
            flush=True,
        )

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        os.environ.pop(DEVICES_ENV, None)  # a later sweep in this process decides again

    def on_job_start(self, config: DictConfig, **kwargs) -> None:
        try:
            devices = self.devices or device_list(self.gpus)
            n_slots = len(devices) * self.jobs_per_gpu
            slot = claim_slot(Path(str(config.hydra.sweep.dir)) / SLOT_DIR, n_slots, self.wait_s)
            device = slot_device(slot, devices)
            assign_device(device)
        except (ValueError, RuntimeError, OSError) as err:
            raise SystemExit(f"hydra/launcher=gpus, job #{config.hydra.job.get('num')}: {err}") from None
        threads = self.threads_per_job or max(1, (os.cpu_count() or 1) // n_slots)
        import torch

        torch.set_num_threads(threads)
        job = config.hydra.job
        log.info(
            f"gpu slot {slot} of {n_slots}: job #{job.get('num')} ({job.get('override_dirname')}) on GPU "
            f"{device} (CUDA_VISIBLE_DEVICES={device}), {threads} CPU thread(s), pid {os.getpid()}"
        )


def assign_device(device: str) -> None:
    """Show this process only ``device``; too late once CUDA is initialised here, which is an error (a job
    would silently share another job's GPU)."""
    if os.environ.get("CUDA_VISIBLE_DEVICES") == device:
        return
    import torch

    if torch.cuda.is_initialized():
        raise RuntimeError(
            f"CUDA was initialised in worker {os.getpid()} before its job was given GPU {device}; "
            "CUDA_VISIBLE_DEVICES can no longer change"
        )
    os.environ["CUDA_VISIBLE_DEVICES"] = device


def check_single_device(config: DictConfig) -> None:
    """One device per job: the slots hand out single GPUs (DDP sweeps go through hydra/launcher=slurm)."""
    trainer = config.get("trainer") or {}
    devices = str(trainer.get("devices", 1))
    if devices not in ("1", "auto", "[0]") or int(trainer.get("num_nodes", 1) or 1) > 1:
        raise SystemExit(
            f"hydra/launcher=gpus gives every job one GPU, but trainer.devices={devices}; "
            "use trainer.devices=1 (several GPUs per job: hydra/launcher=slurm with trainer=ddp)"
        )


if not OmegaConf.has_resolver("gpu_jobs"):
    OmegaConf.register_new_resolver("gpu_jobs", gpu_jobs)
