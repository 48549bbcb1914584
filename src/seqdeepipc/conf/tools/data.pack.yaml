# python -m seqdeepipc.data.pack root=ROOT [size=HxW] [workers=N] [float16=true] [cache_dir=DIR] [seq=1,2,3]
#                                [check=true] [progress=false] [TRAINING OVERRIDE ...]
# The keys, their types and defaults: seqdeepipc.data.pack.PackConfig.
defaults:
  - data.pack_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.data.pack
    header: |-
      ${hydra.help.app_name}: pack a dataset root (root=) into the memory-mapped training cache
      (data.cache=packed), every frame preprocessed once as the training config's data options say, and
      write the window index for each K in seq=. Routes packed with unchanged raw files are kept.
      Every key=value argument that is not one of the keys below is an override of the training config
      (variant=authors, data.depth_range_m=30, profile=quick: python -m seqdeepipc.train --help lists them).
      check=true: only whether the cache is fresh (exit status 1 if not).
