# @package _global_
# The training path as the authors run it: batches of single windows (each window encodes its K frames),
# eager. bench what=fit measures the fast path against it (docs/performance.md).
data:
  clip_windows: 1
compile: false
adamw: default      # torch's choice: a per-parameter loop on the CPU, multi-tensor (foreach) on CUDA
fill_uninitialized_memory: true  # torch's default: under deterministic algorithms every new tensor is NaN-filled
