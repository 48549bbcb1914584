# python -m seqdeepipc.pretrain model=deepipc [data.root=data/study] [pretrain.steps=2000]
# A model's RGB encoder trained on the training frames for segmentation and depth, saved where
# model.net.pretrained=<file> loads it (training.pretrain; docs/learning_check.md).
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - model: seq_deepipc
  - variant: paper
  - speed: reference
  - profile: quick     # its input size and loader; the stage's own steps and batch are below
  - hydra: default

task_name: pretrain
seq: 1              # single frames: the encoder sees no windows
seed: 0
control_dim: 3
device: cpu         # cpu or cuda
pretrain:
  steps: 2000
  batch_size: 16
  lr: 1.0e-3        # AdamW, cosine-annealed to 0 over the steps
  # <out_dir>/<dataset folder>_<torchvision builder>_<H>x<W>.pt, plus its record <file>.json
  out_dir: ${paths.pretrained_dir}
  out: null         # a file path instead of the name above
  progress: true
  keep_existing: false  # true: a file already written is kept and its record printed (make study)
