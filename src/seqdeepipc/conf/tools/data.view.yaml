# python -m seqdeepipc.data.view root=ROOT [route=A,B] [split=test] [seq=K] [windows=N | indices=I,J] [ckpt=PATH]
#     [out=DIR] [max_routes=3] [variant=paper] [size=HxW] [fps=2] [dpi=80] [progress=true]
# The keys, their types and defaults: seqdeepipc.data.view.ViewConfig.
defaults:
  - data.view_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.data.view
    header: |-
      ${hydra.help.app_name}: what the loader hands a network, window by window: per input frame the RGB,
      the labels, the depth target and the BEV, beside the plan, the command, the speed and the control
      target; with ckpt= the checkpoint's own windows and its predictions. A PNG per window and a GIF per
      route under out= (default <paths.log_dir>/view/<dataset>). windows=N spreads N over each route
      (0: every one); indices=3,17 picks them.
