# @package _global_
# One CUDA GPU: python -m seqdeepipc.train trainer=gpu [trainer.precision=32|bf16-mixed|16-mixed]
#   [channels_last=false] [trainer.benchmark=false] [float32_matmul_precision=highest]
#
# Sets keys outside `trainer:` too (hence the _global_ package): the loader's pinned memory and the two
# model-side switches that Lightning's Trainer has no argument for. `make gpu-check` measures them.
defaults:
  - default@trainer

trainer:
  accelerator: gpu
  devices: 1
  # bf16 autocast: no loss scaling needed, about twice the fp32 speed on Ampere / Hopper. GPUs without
  # bf16 (V100, T4): 16-mixed (fp16 autocast + Lightning's GradScaler; MGN / GradNorm handle the scale).
  precision: bf16-mixed
  # CUDA has no deterministic backward of bilinear upsampling (every net's decoders), so
  # deterministic=true would refuse to train; runs are seeded but not bit-repeatable on a GPU.
  deterministic: false
  benchmark: true        # cudnn.benchmark: the input size is fixed, the autotuned kernels are reused

data:
  pin_memory: true       # page-locked batches; Lightning copies them to the GPU with non_blocking=True
  persistent_workers: true

channels_last: true      # NHWC weights and image frames (NavModule): faster convs on tensor cores
float32_matmul_precision: high   # TF32 matmuls when precision=32 (torch's 'highest' = true fp32)
