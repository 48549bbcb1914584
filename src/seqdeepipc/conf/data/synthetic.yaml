# The embedded default: the synthetic campus written by `make data` (python -m seqdeepipc.data.synthetic).
_target_: seqdeepipc.data.datamodule.Go2DataModule
_convert_: all      # plain lists and dicts (checkpoints are read without pickle)
root: ${paths.data_dir}/synthetic
seq_len: ${check_seq:${seq}}
seq_gap: 3          # frames between input frames (authors' seq_gap)
wp_gap: 5           # frames between waypoints (authors' wp_gap)
n_waypoints: 5
bearing_gap: 5      # frames between the two GNSS fixes of the bearing
input_size: [128, 256]
batch_size: 5
num_workers: 2
pin_memory: false
control_dim: ${control_dim}
rp_close: 1.0
tau1: 1.0
tau2: 2.0
command_priority: ${variant.command_priority}
invalid_points: ${variant.invalid_points}
speed_unit: ${variant.speed_unit}
geo_constants: ${variant.geo_constants}
depth_range_m: ${variant.depth_range_m}
bearing_hold: ${variant.bearing_hold}
rp_track_from: ${variant.rp_track_from}
drop_last: authors
seed: ${seed}
