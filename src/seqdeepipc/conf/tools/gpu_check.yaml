# python -m seqdeepipc.gpu_check [out=DIR] [device=cuda|cpu] [models=a,b] [seq=1,3] [tiny=true] ... (make gpu-check)
# The prepared GPU check (seqdeepipc.gpu_check): first step, throughput, training, export and benchmarks on
# one GPU, no downloads; OUT/gpu_check.json and OUT/gpu_check.md; exit status 0 when every gate passes.
# A list key takes a YAML list or a comma-separated string (models=a,b: a list, not a Hydra sweep).
defaults:
  - override hydra/help: seqdeepipc
  - _self_

out: logs/gpu_check  # gpu_check.json, gpu_check.md, the phases' logs and bench/
device: cuda       # cuda, or cpu (with tiny=true: the whole logic at toy size, how the tests run it)
models: null       # null = the registry's study models
seq: [1, 3]        # the K of the first step and throughput phases (each of 1, 2, 3)
size: null         # input H x W (multiples of 32), HxW or [H, W]; null = 128x256 (32x64 with tiny=true)
batch: null        # batch size; null = 5 (2 with tiny=true)
steps: null        # throughput steps per model and K; null = 50 (2 with tiny=true)
epochs: null       # epochs of the training phase; null = 3 (1 with tiny=true)
precisions: ["32", bf16-mixed, 16-mixed]  # of the first step
train: true        # phases 3 and 4 (training on CPU and device, export of the device-trained checkpoint)
bench: true        # phase 5 (python -m seqdeepipc.bench device=<device>, time-capped into <out>/bench)
budget: 480.0      # seconds for the whole check; the benchmarks get what is left
workers: null      # data generation and loading workers; null = 8 (0 with tiny=true)
threads: 0         # torch CPU threads here and in the training runs; 0 = torch's default
tiny: false        # toy sizes (explicit values still win)

hydra:
  run:
    dir: ${out}    # the run's .hydra/ and gpu_check.log beside the report
  job:
    chdir: false
  help:
    app_name: python -m seqdeepipc.gpu_check
    groups: ""
    header: |-
      ${hydra.help.app_name}: the prepared GPU check (make gpu-check): for each model and K one training
      step on the CPU and the device in each precision (losses must agree), throughput, a quick training
      on both (test metrics must agree), the export of the device-trained checkpoint, the CUDA benchmarks.
      Writes <out>/gpu_check.json and <out>/gpu_check.md; exit status 0 when every gate passes.

      Main keys: out=DIR device=cuda|cpu models=a,b seq=1,3 precisions=32,bf16-mixed,16-mixed train=true
      bench=true budget=SECONDS tiny=true (device=cpu tiny=true: the plumbing at toy size on a CPU).
