# submitit in local mode: hydra/launcher=submitit_local
#
# The SLURM launcher's code path (pickled job, submitit folder, result collection) on this machine: each
# job runs in its own local process, all at once. Use it to try a SLURM set-up before queueing. This
# file replaces the plugin's config of the same name (a config cannot extend one of its own name), so it
# lists every key the launcher reads. One task per job: local mode does not start DDP ranks.
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60         # per job, minutes
cpus_per_task: null
gpus_per_node: null     # local mode: GPUs visible to each job (CUDA_VISIBLE_DEVICES), null = all
tasks_per_node: 1
mem_gb: null
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
