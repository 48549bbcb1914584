# python -m seqdeepipc.study.label_reader [view=bev|image|none] [coords=true] [steps=...] [batch=...] [TRAINING OVERRIDE ...]
# The keys, their types and defaults: seqdeepipc.study.label_reader.ReaderConfig.
defaults:
  - study.label_reader_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.study.label_reader
    header: |-
      ${hydra.help.app_name}: what a network that reads a perfect segmentation learns to drive at a budget.
      A small conv reader trained from scratch on the current frame's labelled classes (view=image, or
      view=bev: splatted into the models' BEV; view=none: no map, no camera) with the route inputs,
      steps x batch random training windows, scored on the test windows with the networks' metrics.
      Every other key=value argument is a training override (after seq=1 profile=quick; e.g.
      data.root=data/study; python -m seqdeepipc.train --help lists them).
