# python -m seqdeepipc.synthetic.preview out=realism.png [seed=S] [frames=N] [width=W]
# The keys, their types and defaults: seqdeepipc.synthetic.preview.PreviewConfig.
defaults:
  - synthetic.preview_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.synthetic.preview
    header: |-
      ${hydra.help.app_name}: one frame of a fresh synthetic world, clean and with each sensor-realism effect
      (RGB on top, depth below), into the PNG out=; the frame of route train/0 with the fastest turn among
      the first frames=, rendered width= pixels wide.
