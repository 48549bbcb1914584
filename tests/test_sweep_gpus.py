"""hydra/launcher=gpus on a machine without a GPU: which GPUs a sweep spreads over (given or detected, a
faked count), the launcher's number of jobs, slots claimed by worker processes, the device each job is
shown, the refusals; and (slow) a joblib sweep of three jobs over two faked GPUs.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from seqdeepipc.config import CONF_DIR
from seqdeepipc.sweeping import gpu_slots
from seqdeepipc.sweeping.gpu_slots import DEVICES_ENV, GpuSlots, device_list
from test_sweep import TINY, clean_env, run, tail


@pytest.fixture
def no_gpu(monkeypatch):
    """This machine as seen by the assignment: no CUDA_VISIBLE_DEVICES, no inherited list, no GPU."""
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    monkeypatch.delenv(DEVICES_ENV, raising=False)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 0)


def test_devices_given_detected_or_refused(no_gpu, monkeypatch):
    assert device_list(2) == ["0", "1"]  # no GPU here: the count is taken as given
    with pytest.raises(ValueError, match=r"no GPU found .* give the count with hydra.callbacks.gpus.gpus=N"):
        device_list(None)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 4)
    assert device_list(None) == ["0", "1", "2", "3"] and device_list(2) == ["0", "1"]
    with pytest.raises(
        ValueError, match=r"gpus=5, but only 4 GPU\(s\) found \(torch.cuda.device_count\(\)\)"
    ):
        device_list(5)
    env = {"CUDA_VISIBLE_DEVICES": "3,5,GPU-8f2a"}  # ids or UUIDs pass through as CUDA names them
    assert device_list(None, env) == ["3", "5", "GPU-8f2a"] and device_list(2, env) == ["3", "5"]
    with pytest.raises(
        ValueError, match=r"gpus=4, but only 3 GPU\(s\) found \(CUDA_VISIBLE_DEVICES='3,5,GPU-8f2a'\)"
    ):
        device_list(4, env)
    assert device_list(None, {"CUDA_VISIBLE_DEVICES": "1,-1,2"}) == ["1"]  # CUDA stops at an invalid entry
    # a worker takes the launching process's choice, whatever it would detect itself
    assert device_list(None, {DEVICES_ENV: "3,5", "CUDA_VISIBLE_DEVICES": "3"}) == ["3", "5"]
    with pytest.raises(ValueError, match=r"hydra.callbacks.gpus.gpus='two': expected a positive integer"):
        device_list("two")


def test_launcher_config_runs_gpus_times_jobs_per_gpu_workers(no_gpu):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", ["hydra/launcher=gpus", "hydra.callbacks.gpus.gpus=2",
                                "hydra.callbacks.gpus.jobs_per_gpu=3"], return_hydra_config=True)  # fmt: skip
        default = compose(
            "train", ["hydra/launcher=gpus", "hydra.callbacks.gpus.gpus=1"], return_hydra_config=True
        )
        zero = compose("train", ["hydra/launcher=gpus", "hydra.callbacks.gpus.gpus=1",
                                 "hydra.callbacks.gpus.jobs_per_gpu=0"], return_hydra_config=True)  # fmt: skip
    launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert launcher["_target_"] == "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
    assert launcher["n_jobs"] == 6
    assert default.hydra.launcher.n_jobs == 4  # 4 jobs per GPU by default
    callback = OmegaConf.to_container(cfg.hydra.callbacks.gpus)
    assert callback == {"_target_": "seqdeepipc.sweeping.gpu_slots.GpuSlots", "jobs_per_gpu": 3, "gpus": 2,
                        "threads_per_job": None}  # fmt: skip
    # beside the sweep's own callback
    assert cfg.hydra.callbacks.sweep._target_ == "seqdeepipc.sweeping.callback.SweepCallback"
    with pytest.raises(Exception, match=r"jobs_per_gpu=0: expected a positive integer"):
        zero.hydra.launcher.n_jobs  # noqa: B018


# A worker process: claim a slot, print it (or the error), hold it until its stdin closes.
HOLD = (
    "import sys; from pathlib import Path; from seqdeepipc.sweeping.gpu_slots import claim_slot\n"
    "try:\n    print(claim_slot(Path(sys.argv[1]), 4, wait_s=float(sys.argv[2]), poll_s=0.05), flush=True)\n"
    "except RuntimeError as err:\n    print(err, flush=True)\n    sys.exit(3)\n"
    "sys.stdin.read()\n"
)


def worker(lock_dir: Path, wait_s: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", HOLD, str(lock_dir), str(wait_s)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)  # fmt: skip


def test_worker_processes_claim_distinct_slots_and_free_them_when_they_end(tmp_path):
    workers = [worker(tmp_path, 30) for _ in range(4)]
    try:
        slots = {w.pid: int(w.stdout.readline()) for w in workers}
        assert sorted(slots.values()) == [0, 1, 2, 3]  # one slot each
        assert sorted(gpu_slots.slot_device(s, ["0", "1"]) for s in slots.values()) == ["0", "0", "1", "1"]
        late = worker(tmp_path, 0.3)
        assert late.wait(60) == 3
        assert re.fullmatch(r"no free GPU slot among 4 in .* after 0 s: more worker processes than gpus x "
                            r"jobs_per_gpu \(is hydra.launcher.n_jobs overridden\?\)\n", late.stdout.read())  # fmt: skip
        victim = next(w for w in workers if slots[w.pid] == 2)
        victim.kill()  # a dying worker's lock goes with it
        victim.wait(10)
        replacement = worker(tmp_path, 30)
        workers.append(replacement)
        assert int(replacement.stdout.readline()) == 2
    finally:
        for w in workers:
            w.stdin.close()  # the holders end
            w.wait(30)


def job_config(sweep_dir: Path, num: int):
    return OmegaConf.create({"hydra": {"sweep": {"dir": str(sweep_dir)},
                                       "job": {"num": num, "override_dirname": f"seed={num}"}}})  # fmt: skip


def test_a_job_sees_only_its_slots_gpu(tmp_path, monkeypatch, no_gpu, caplog):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "4,6")  # the launching process's view
    threads = torch.get_num_threads()
    callback = GpuSlots(jobs_per_gpu=2, gpus=None, threads_per_job=1)
    try:
        callback.on_multirun_start(OmegaConf.create({"trainer": {"devices": 1}}))
        assert callback.devices == ["4", "6"] and os.environ[DEVICES_ENV] == "4,6"
        with caplog.at_level("INFO", logger="seqdeepipc.sweeping.gpu_slots"):
            callback.on_job_start(job_config(tmp_path, 0))
            assert os.environ["CUDA_VISIBLE_DEVICES"] == "4"  # slot 0 -> the first GPU
            assert torch.get_num_threads() == 1
            callback.on_job_start(job_config(tmp_path, 5))  # the next job of this worker keeps its slot
            assert os.environ["CUDA_VISIBLE_DEVICES"] == "4"
        assert (
            "gpu slot 0 of 4: job #5 (seed=5) on GPU 4 (CUDA_VISIBLE_DEVICES=4), 1 CPU thread(s)"
            in caplog.text
        )
        assert sorted(p.name for p in (tmp_path / ".gpu_slots").iterdir()) == ["0.lock"]
        callback.on_multirun_end(OmegaConf.create({}))
        assert DEVICES_ENV not in os.environ
    finally:
        gpu_slots.release_slot()
        torch.set_num_threads(threads)


def test_one_device_per_job_and_no_late_switch(tmp_path, monkeypatch, no_gpu):
    callback = GpuSlots(gpus=2)
    with pytest.raises(
        SystemExit, match=r"gives every job one GPU, but trainer.devices=2; use trainer.devices=1"
    ):
        callback.on_multirun_start(OmegaConf.create({"trainer": {"devices": 2}}))
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0")
    monkeypatch.setattr(torch.cuda, "is_initialized", lambda: True)
    with pytest.raises(
        RuntimeError, match=r"CUDA was initialised in worker \d+ before its job was given GPU 1"
    ):
        gpu_slots.assign_device("1")
    gpu_slots.assign_device("0")  # already the one it sees: nothing to change
    late = GpuSlots(gpus=2)
    late.devices = ["1", "0"]  # slot 0 is GPU 1, not the one this process already sees
    with pytest.raises(SystemExit, match=r"hydra/launcher=gpus, job #0: CUDA was initialised in worker"):
        late.on_job_start(job_config(tmp_path, 0))  # not a warning: Hydra would let the job run anyway
    gpu_slots.release_slot()
    with pytest.raises(ValueError, match=r"jobs_per_gpu=-1: expected a positive integer"):
        GpuSlots(jobs_per_gpu=-1)


@pytest.mark.slow  # three smoke jobs in two joblib workers: about a minute on 2 idle cores
def test_gpus_launcher_sweep_spreads_jobs_over_faked_gpus(synthetic_root, tmp_path):
    args = [sys.executable, "-m", "seqdeepipc.sweep", "model=seq_deepipc", "seq=1", "seed=0,1,2",
            f"data.root={synthetic_root}", "hydra/launcher=gpus", "gpus=2", "jobs_per_gpu=1", *TINY]  # fmt: skip
    env = clean_env(CUDA_VISIBLE_DEVICES="")  # nothing visible: the two GPUs are faked
    env.pop("CUDA_VISIBLE_DEVICES")
    code = run(args, env, tmp_path / "gpus.log", cwd=tmp_path)
    assert code == 0, tail(tmp_path / "gpus.log")
    log = (tmp_path / "gpus.log").read_text()
    assert "hydra/launcher=gpus: 2 GPU(s) [0, 1] x 1 job(s) each = 2 concurrent jobs" in log
    assert "Joblib.Parallel(n_jobs=2" in log
    (sweep_dir,) = (tmp_path / "logs" / "sweeps").iterdir()
    seen = {}
    for seed in range(3):
        job_log = (sweep_dir / f"seq_deepipc-K1-s{seed}" / "train.log").read_text()
        (match,) = re.findall(r"gpu slot (\d) of 2: job #\d \(.*\) on GPU (\d) .*, pid (\d+)", job_log)
        slot, device, pid = match
        assert device == slot  # 2 GPUs, 1 job each: slot s is GPU s
        seen.setdefault(pid, set()).add(device)
        assert (sweep_dir / f"seq_deepipc-K1-s{seed}" / "result.json").exists()
    assert len(seen) == 2 and all(len(devices) == 1 for devices in seen.values())  # a worker keeps its GPU
    assert {d for devices in seen.values() for d in devices} == {"0", "1"}
    assert "Missing" not in (sweep_dir / "comparison.md").read_text()
