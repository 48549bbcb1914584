# variant=authors: the released code (oskarnatan/Seq-DeepIPC 5680f89) with its constants and quirks.
name: authors
rgb_order: bgr            # cv2.imread order, fed as is
rgb_scale: imagenet_255   # ImageNet normalisation applied to 0..255 values (no /255)
invalid_points: authors   # NaN -> 0, +inf -> 39.99999, -inf -> 0.2 (NaN piles into the ego BEV cell)
speed_unit: authors_kmh_x25   # movement * hz * gap * 3.6: 25x too large at hz=1, in km/h
geo_constants: authors    # 40,008,000 / 40,075,000 m circumference constants
command_priority: right_first # data.py tests "right" first
depth_range_m: 39.99999   # the code's divisor
bearing_hold: false       # atan2(0, 0) = north when two fixes coincide
rp_track_from: first_window  # the tracker starts at the first window's current frame
bev_grid: authors         # +-8 m lateral, 0..16 m forward, round half to even
temporal_fusion: sum      # sum of per-frame BEV-encoder features
mgn_bottleneck: as_coded  # indices 209 / 500: a BatchNorm weight and the fusion Linear
ema_alpha: 0.5            # unused with sum
blend_policy: authors     # mlp_pid_control: throttle gating 0.1, fixed 0.5/0.5, lateral from the MLP
turn_sign: 1              # PID turn blended into the orientation channel without a sign change
pid_reset_per_route: false  # the PID state carries over all test frames and routes
weighting_groups: null    # one MGN weight per task (ss, de, wp, ctrl)
lr: 1.0e-4
weight_decay: 1.0e-3
lr_patience: 5
lr_factor: 0.5
min_lr: 1.0e-7
early_stop_patience: 40
