# python -m seqdeepipc.export.selfcheck [out=logs/runtime-check] [frames=40] [input_size=32x64] (make runtime-check's first step)
# The keys, their types and defaults: seqdeepipc.export.selfcheck.PrepareCommand.
defaults:
  - export.selfcheck_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.export.selfcheck
    header: |-
      ${hydra.help.app_name}: make runtime-check's first step, in the project venv: a synthetic test route
      (<out>/data) and a freshly built net file of the proposed model (<out>/net.pt) to export and run
      through the onboard runtime (python -m seqdeepipc.runtime.selfcheck record / check; docs/deploy.md).
      A dataset already at <out>/data from the same settings is kept.

      Keys: out=DIR seed=N frames=N frame_size=HxW (the camera) input_size=HxW (the net; the export's
      net_file.input_size must equal it).
