# python -m seqdeepipc.demo [TRAINING OVERRIDE ...] (make demo)
# The keys, their types and defaults: seqdeepipc.demo.DemoConfig.
defaults:
  - demo_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.demo
    header: |-
      ${hydra.help.app_name}: the main job on the embedded default: train Seq-DeepIPC with seq=3 under
      profile=demo on the synthetic dataset, test it, set its test metrics beside the trivial baselines,
      export the best checkpoint to TorchScript and print where the run is in MLflow. Every key=value
      argument is a training override (model=<name> seq=1 trainer.max_epochs=5; python -m seqdeepipc.train
      --help lists them); paths.* ones go to the export too.
