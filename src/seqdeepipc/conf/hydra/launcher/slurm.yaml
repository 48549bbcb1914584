# SLURM through hydra-submitit-launcher: python -m seqdeepipc.sweep hydra/launcher=slurm \
#     hydra.launcher.partition=gpu [hydra.launcher.timeout_min=1440] [trainer=ddp trainer.devices=4] ...
#
# One SLURM array job per sweep, one array task per cell; submitit pickles the job and its config into
# ${hydra.sweep.dir}/.submitit/ and collects the results there. The sweep's first process stays alive
# while the array runs (run it inside tmux / screen, or from a small CPU allocation) so it can build the
# tables at the end. sbatch exports the submitting environment, so SEQDEEPIPC_PARENT_RUN_ID and
# SEQDEEPIPC_SWEEP_ID reach every task; jobs on other machines also need logger.tracking_uri=http://...
# (a tracking server, docs/sweeps.md) and a data.root they can read.
#
# DDP: srun starts tasks_per_node tasks on each of `nodes` nodes and Lightning joins them (its SLURM
# environment), so the three resource keys follow the trainer: with trainer=ddp they are
# trainer.devices tasks and GPUs per node on trainer.num_nodes nodes.
defaults:
  - submitit_slurm      # the plugin's schema: every key below is type-checked
  - _self_

partition: null                           # the SLURM partition (sbatch -p); set it for your cluster
account: null                             # sbatch -A, if your cluster bills an account
qos: null
constraint: null                          # e.g. a100
timeout_min: 1440                         # wall-clock limit per job, minutes (the paper profile trains to early stop)
nodes: ${oc.select:trainer.num_nodes,1}   # nodes per job
tasks_per_node: ${trainer.devices}        # one task per GPU: Lightning's DDP ranks
gpus_per_node: ${trainer.devices}         # 0 on a CPU partition
cpus_per_task: 8                          # data-loading workers + the main process
mem_gb: 32                                # per node
array_parallelism: 36                     # at most this many jobs of the array at once
max_num_timeout: 0                        # resubmissions after a timeout (resume with ckpt_path=last)
setup: []                                 # shell lines before srun, e.g. ["source .venv/bin/activate"]
additional_parameters: {}                 # other sbatch options, e.g. {mail-type: END}
