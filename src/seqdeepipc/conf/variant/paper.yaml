# variant=paper: the paper as written (the default). Every key here has a twin in variant/authors.yaml;
# docs/variants.md lists the differences. Where the paper is silent, the value says why it was chosen.
name: paper
# --- inputs ---------------------------------------------------------------------------------------------
rgb_order: rgb            # network input colour order (authors: cv2 BGR)
rgb_scale: imagenet       # /255 then ImageNet mean/std (paper silent; what ImageNet weights expect)
invalid_points: nan       # invalid cloud points stay NaN: masked out of the BEV and the depth loss
speed_unit: mps           # GNSS speed in m/s
geo_constants: wgs84      # WGS84 radii of curvature C_m, C_e (paper's local transform)
command_priority: left_first   # the paper's case list tests "left" first
depth_range_m: 40.0       # depth target = range / 40 m, clipped to [0, 1]
bearing_hold: true        # identical consecutive fixes (standing robot) keep the last bearing
rp_track_from: route_start  # route points are tracked from the first frame, as the robot sees them online
# --- BEV --------------------------------------------------------------------------------------------------
bev_grid: paper           # x in (0,16] m forward, y in [-16,16] m, 128x256, floor indexing
temporal_fusion: ema      # eq. bev_ema: exponential smoothing of the K BEV maps, encoded once
mgn_bottleneck: conv      # features.8.0 / fusion.0: the last shared conv, as in xr14
ema_alpha: 0.5            # paper gives alpha in (0,1] without a value
# --- control ----------------------------------------------------------------------------------------------
blend_policy: paper       # eq. blend: gate on ||u|| >= epsilon, beta-weighted mix
turn_sign: -1             # PID turn mapped to the joystick convention (negative rx = left)
pid_reset_per_route: true # the PID state starts fresh on every test route
# --- training protocol (paper, "Training") -----------------------------------------------------------------
weighting_groups:         # L_total = a_percep (L_seg + L_depth) + a_wp L_wp + a_ctrl L_ctrl
  percep: [seg, depth]
  waypoints: [waypoints]
  control: [control]
lr: 1.0e-4
weight_decay: 1.0e-4
lr_patience: 5
lr_factor: 0.5
min_lr: 1.0e-6
early_stop_patience: 30
