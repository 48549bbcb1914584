# python -m seqdeepipc.gpu_check [out=DIR] [device=cuda|cpu] [models=a,b] [seq=1,3] [tiny=true] ... (make gpu-check)
# The prepared GPU check (seqdeepipc.gpu_check): first step, throughput, training, export and benchmarks on
# one GPU, no downloads; OUT/gpu_check.json and OUT/gpu_check.md; exit status 0 when every gate passes.
# The keys, their types and defaults: seqdeepipc.gpu_check.GpuCheckConfig (a null size, batch, steps,
# epochs or workers: gpu_check.FULL's, or TINY's with tiny=true).
defaults:
  - gpu_check_schema
  - override hydra/help: seqdeepipc
  - _self_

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
      A null size, batch, steps, epochs or workers takes the full check's value (gpu_check.FULL), with
      tiny=true the toy one (gpu_check.TINY).
