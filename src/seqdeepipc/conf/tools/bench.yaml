# python -m seqdeepipc.bench [models=a,b] [seq=1,3] [what=cost,eager,...] [device=cpu,cuda] [out=DIR] [quick=true]
# Speed benchmarks (seqdeepipc.bench): what each model and K costs to train and to run onboard. Results in
# <out>/results.json and <out>/results.md. A list key takes a YAML list (models=[a,b]) or, as it always has,
# a comma-separated string (models=a,b: the command reads the bare comma as a list, not a Hydra sweep).
defaults:
  - override hydra/help: seqdeepipc
  - _self_

what: [cost, eager, torchscript, streaming, train, matmul, bev, data, synthetic, closed_loop, fit]  # the benchmarks, run in this order
models: null       # null = the registry's study models (python -m seqdeepipc.nets lists them)
seq: [1, 3]        # the K (input frames) to measure
device: null       # cpu and/or cuda; null = cpu, plus cuda when torch sees a GPU
out: logs/bench    # results.json, results.md (and profiles/ with profile=true) go here
root: null         # a dataset for `data` (null = a generated one)
size: 128x256      # input H x W (multiples of 32); HxW or [H, W]
repeats: null      # timed runs per figure at least; null = 3 (1 with quick=true)
min_time: null     # seconds of timed latency runs per figure at least (up to 30 runs); null = 1 (0 with quick=true)
warmup: null       # untimed runs before the timed ones; null = 1 (1 with quick=true)
train_repeats: null  # timed training steps; null = 2 (1 with quick=true)
batches: null      # batches per `bev` / `data` figure; null = 20 (5 with quick=true)
workers: [0, 2]    # loader workers measured by `data`
cache: [none, packed]  # `data` reads the raw files (none) and/or the packed cache (packed)
batch_size: 5      # training / BEV / loader batch
frames: null       # frames per route of generated datasets; null = 60 (30 with quick=true)
threads: 0         # torch intra-op threads; 0 = torch's default (on a shared CPU threads=1 is often faster)
matmul_n: null     # n of the n x n matmuls of the peak (`matmul`, `train`'s share); null = 2048 on CPU, 8192 on CUDA.
                   # A CPU without native bf16 (no AVX512-BF16 / AMX) emulates it: bf16 at 2048 takes minutes there
variants: null     # fp32, bf16, fp32_cl, bf16_cl (bf16 autocast and/or channels_last); null = fp32 on CPU, all four on CUDA
fusions: [ema, sum]  # temporal fusions of the BEV nets timed by `streaming`
heads: [full]      # the artifacts `torchscript` and `streaming` time, interleaved: full (every output) and/or drive (export
                   # heads=drive: no training-only decoders), each optionally +freeze, +fold, +channels_last (export optimize=);
                   # with full and others, results.md gives each one's latency / full's (per-round ratios, median / min / max)
fit_paths: [reference, fast]  # `fit`: the training paths (conf/speed/) timed side by side through a Lightning fit
fit_steps: 6       # `fit`: timed training batches per fit, after `warmup` untimed ones (compilation, first reads)
quick: false       # true: the same measurements with the fewest repeats (explicit values still win)
profile: false     # true: torch.profiler top-ops tables per measured step into <out>/profiles/

hydra:
  run:
    dir: ${out}    # the run's .hydra/ (config, overrides) and bench.log beside the results
  job:
    chdir: false
  help:
    app_name: python -m seqdeepipc.bench
    groups: ""
    header: |-
      ${hydra.help.app_name}: speed benchmarks of every model and K (parameters, GFLOPs, memory, latency
      eager / TorchScript / streaming, training throughput, BEV projection, data loading, the generator,
      the closed loop), into <out>/results.json and <out>/results.md with a targets section.

      Main keys: models=a,b (default: the study models) seq=1,3 what=cost,eager,... device=cpu,cuda
      out=DIR size=HxW quick=true threads=N. Lists: a,b or [a,b].
