# python -m seqdeepipc.synthetic.map_figure out=DIR [seed=S] [split=train] [index=I] [frames=N] [width=W]
# The keys, their types and defaults: seqdeepipc.synthetic.map_figure.MapFigureConfig.
defaults:
  - synthetic.map_figure_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.synthetic.map_figure
    header: |-
      ${hydra.help.app_name}: what a route of the synthetic world is made of, into out=DIR: world_map.png
      (walkways, the lane, the walk, the route points, the obstacles) and sidestep.png (the camera view where
      the walk leaves the lane the most). The route: the widest sidestep of split='s first 8, or index=.
