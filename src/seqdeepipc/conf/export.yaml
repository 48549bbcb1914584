# python -m seqdeepipc.export ckpt_path=logs/runs/.../checkpoints/best.ckpt [format=[torchscript,onnx]] [out_dir=...]
# Writes <name>.ts + manifest.json (+ <name>.onnx where the network allows and onnx/onnxruntime are installed),
# each checked against the eager network before it is written. The model, K, gaps, input size, variant
# and MLflow run come from the checkpoint itself.
defaults:
  - _self_
  - paths: default

task_name: export
ckpt_path: ???            # a training checkpoint (.ckpt) or a net file (python -m seqdeepipc.nets.convert output)
format: [torchscript, onnx]  # on the command line format=torchscript or format=[torchscript,onnx] (a bare comma means a sweep to Hydra); onnx is skipped with a message when it cannot be made
name: null                # artifact name; null = <model>_K<K> (<model>_K<K>_drive with heads=drive)
out_dir: null             # null = ${export_root}/<name>
export_root: ${paths.log_dir}/export
tolerance: 1.0e-5         # max abs diff allowed between the exported graph and the eager network
mlflow: true              # log the files to the checkpoint's training run (when it names one)
require_onnx: false       # true: an ONNX graph that cannot be made or fails the parity check fails the export
frame_rate_hz: null       # override the training frame rate (only needed when the checkpoint cannot tell it)
heads: full               # full = every output (seg, depth, bev, waypoints, control as the net has them); drive = without the
                          # decoders that feed only a training loss (name <model>_K<K>_drive), its outputs equal the full ones
optimize: []              # some of freeze (exact: weights as constants, inlined), fold (freeze + conv-BN folds), channels_last
                          # (NHWC weights); fold and channels_last change rounding (checked within tolerance); docs/deploy.md
check_runtimes: null      # python interpreters (torch + numpy) to load + run the artifact in; manifest.json "portability" (make export fills in .venv-runtime-*)

# Only for a net file (e.g. an authors' checkpoint converted with seqdeepipc.nets.convert): it carries no
# input spec, so say how the network was trained. Defaults: the authors' released setup (K = 3 frames
# 3 stored frames apart, waypoints every 5 frames, 128 x 256 input, the real recordings' 1 Hz).
net_file:
  variant: null           # null = inferred from the net's switches (converted authors' layouts -> authors)
  seq_len: 3
  seq_gap: 3
  wp_gap: 5
  n_waypoints: 5
  bearing_gap: 5
  input_size: [128, 256]
  frame_rate_hz: 1.0

hydra:
  run:
    dir: ${paths.log_dir}/export/_runs/${now:%Y%m%d-%H%M%S}-${pid:}
  job:
    name: export         # the job's name (its log file), as when the command was one module, export.py
    chdir: false
