# @package hydra
# Several jobs per GPU, one GPU per job: hydra/launcher=gpus [hydra.callbacks.gpus.jobs_per_gpu=4]
#     [hydra.callbacks.gpus.gpus=2]      (python -m seqdeepipc.sweep ... jobs_per_gpu=4 gpus=2 says the same)
#
# hydra-joblib-launcher with one worker process per slot (gpus x jobs_per_gpu of them); each worker
# claims a slot when it starts its first job and keeps it, and its jobs see only the slot's GPU
# (CUDA_VISIBLE_DEVICES, set before the job touches CUDA; seqdeepipc/sweeping/gpu_slots.py). gpus: null = every
# GPU this process sees (CUDA_VISIBLE_DEVICES, else torch.cuda.device_count()). Each job trains on one
# device (trainer.devices=1); DDP sweeps go through hydra/launcher=slurm.
defaults:
  - joblib@launcher   # the plugin's schema: every launcher key is type-checked
  - _self_

launcher:
  n_jobs: ${gpu_jobs:${hydra.callbacks.gpus.jobs_per_gpu},${hydra.callbacks.gpus.gpus}}
  timeout: null       # per job, null: none
callbacks:
  gpus:
    _target_: seqdeepipc.sweeping.gpu_slots.GpuSlots
    jobs_per_gpu: 4     # small nets at batch 5 leave an H100 mostly idle: 4 share it (docs/sweeps.md)
    gpus: null
    threads_per_job: null   # torch CPU threads per job; null = CPU cores / concurrent jobs
