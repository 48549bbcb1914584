# Data-parallel training over several GPUs and nodes: trainer=ddp [trainer.devices=4] [trainer.num_nodes=2]
#
# One process (rank) per device, each drawing its own shard of the data (Lightning inserts a
# DistributedSampler), gradients all-reduced in each backward; the effective batch is
# devices x num_nodes x data.batch_size. Backend: NCCL on GPUs, gloo on CPUs
# (trainer.accelerator=cpu trainer.devices=2 is how the tests run it).
#
# How the ranks start:
# - one run on one machine: `python -m seqdeepipc.train trainer=ddp ...` starts rank 0; Lightning starts
#   the other ranks by re-running the same command line in the same run folder.
# - a sweep: only with hydra/launcher=slurm, whose srun starts tasks_per_node = trainer.devices tasks
#   on trainer.num_nodes nodes. Never `-m` with ddp under the basic, parallel or slurm_local launcher:
#   every rank would re-run the whole sweep (the sweep callback refuses it before any job starts).
#
# What runs per rank (NavModule: manual optimisation; task weighting with MGN / GradNorm): see
# docs/sweeps.md, "DDP". Test on one device (evaluate) for the per-frame CSV and the blended control.
defaults: [default]
strategy: ddp
accelerator: gpu
devices: 2          # per node: GPUs (or CPU processes with accelerator=cpu); an integer, SLURM reads it
num_nodes: 1
sync_batchnorm: false   # each rank normalises with its own batch's statistics, like one-GPU training
