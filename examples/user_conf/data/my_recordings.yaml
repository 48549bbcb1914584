# Your own Go2 recordings in the dataset layout (docs/configs.md): everything as for the Seq-DeepIPC
# recordings (the package's data/go2.yaml), only the folder and the frame rate are yours.
#   python -m seqdeepipc.train hydra.searchpath=[file:///abs/path/to/examples/user_conf] data=my_recordings
defaults:
  - go2
  - _self_

root: ${oc.env:MY_RECORDINGS,/data/my_recordings}   # the folder holding train_routes/, val_routes/, test_routes/
frame_rate_hz: 15.0   # the rate your recorder wrote frames at (the real dataset's loader assumes 1 Hz)
