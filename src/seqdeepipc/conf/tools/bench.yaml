# python -m seqdeepipc.bench [models=a,b] [seq=1,3] [what=cost,eager,...] [device=cpu,cuda] [out=DIR] [quick=true]
# Speed benchmarks (seqdeepipc.bench): what each model and K costs to train and to run onboard. Results in
# <out>/results.json and <out>/results.md. The keys, their types, defaults and meanings:
# seqdeepipc.benchmarks.args.BenchArgs (a list key takes models=a,b or models=[a,b]).
defaults:
  - bench_schema
  - override hydra/help: seqdeepipc
  - _self_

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
