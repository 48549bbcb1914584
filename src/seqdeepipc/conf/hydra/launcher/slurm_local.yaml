# submitit in local mode: hydra/launcher=slurm_local
#
# The SLURM launcher's code path (pickled job, submitit folder, result collection) on this machine:
# each job runs in its own local process, all at once. Use it to try a set-up before queueing it on
# SLURM. One task per job: local mode starts no DDP ranks.
# The plugin's own config stays available as hydra/launcher=submitit_local; it hides the GPUs from
# the jobs (its gpus_per_node is unset, which submitit's local executor reads as 0).
defaults:
  - submitit_local  # the plugin's schema: every key is type-checked
  - _self_

timeout_min: 60     # per job, minutes
gpus_per_node: 1    # each job sees GPU 0 (submitit sets CUDA_VISIBLE_DEVICES to the first n; 0 hides all)
tasks_per_node: 1
