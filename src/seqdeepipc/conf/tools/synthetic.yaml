# python -m seqdeepipc.synthetic out=DIR [routes=16,5,5] [frames=200] [size=144x256] [seed=S] [workers=N]
#     [realism=none] [effects.EFFECT=on|off] [effects.EFFECT.FIELD=VALUE] [world.PART.FIELD=VALUE] [overwrite=true]
# The keys, their types and defaults: seqdeepipc.synthetic.__main__.SyntheticCommand.
defaults:
  - synthetic_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.synthetic
    header: |-
      ${hydra.help.app_name}: write a synthetic Go2 dataset root (out=DIR, the layout of the real recordings):
      a procedural campus, an operator who walks the robot along mapped routes, the camera, GNSS and labels.
      routes=TRAIN,VAL,TEST route counts, frames= per route, size=HxW of the raw images, seed= of the worlds.
      realism=all|none switches every sensor effect; effects.close_occlusion=off or
      effects.motion_blur.exposure_s=0.016 sets one; world.route.rp_max_spacing_m=30 any field of the world
      (a pair as world.route.map_error_m=[0.5,1.5]). docs/synthetic.md lists them.
