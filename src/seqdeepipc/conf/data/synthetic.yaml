# The embedded default: the synthetic campus written by `make data` (python -m seqdeepipc.synthetic).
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
pin_memory: null    # null: pinned when the trainer runs on CUDA; true / false force it
persistent_workers: true  # keep loader workers between epochs (only with num_workers > 0)
control_dim: ${control_dim}
rp_close: 5.0       # synthetic route points carry a map error of up to 3 m (route.map_error_m): pop within 5 m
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
# packed: frames preprocessed once into a memory-mapped cache under <root>/.seqdeepipc_cache/packed/
# (or cache_dir), packed on first use and repacked when stale; none: decode the raw files every time.
cache: packed
cache_build: true   # false: refuse a missing or stale packed cache (with the reason) instead of packing
cache_dtype: float32  # float16 halves points / depth in the cache (error: see README, Performance)
cache_dir: null     # null: <root>/.seqdeepipc_cache (index and packed cache); set it for a read-only root
# Training batches of clips: up to clip_windows consecutive windows of a route, seq_gap frames apart, so
# that they share frames and each distinct frame is encoded once (data.clips, training.clips). 1 = single
# windows in random order, as the authors.
clip_windows: 1
test_batch_size: null  # null = batch_size; the test's outputs do not depend on it (eval mode), its time does
