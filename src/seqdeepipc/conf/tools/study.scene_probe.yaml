# python -m seqdeepipc.study.scene_probe [data.root=...] [TRAINING OVERRIDE ...]
# The keys, their types and defaults: seqdeepipc.study.scene_probe.ProbeConfig.
defaults:
  - study.scene_probe_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.study.scene_probe
    header: |-
      ${hydra.help.app_name}: is what the operator reacts to in the scene, not in the route inputs? The
      learning check's no-camera trees ([rp1, rp2, speed, command]) and the same trees given the scene's truth
      (the lane ahead, the nearest obstacles ahead), fitted on the training windows, scored on the test ones.
      Every key=value argument is a training override (after seq=1 profile=quick; e.g. data.root=data/study;
      python -m seqdeepipc.train --help lists them).
