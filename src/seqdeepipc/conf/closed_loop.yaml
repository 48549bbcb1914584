# python -m seqdeepipc.closed_loop artifact=logs/export/seq_deepipc_K3 [routes=test] [episodes=N] [seed=S] [out_dir=...]
# The exported policy (through the onboard runtime) walks the kinematic Go2 along the routes of a split of
# the synthetic world, rebuilt exactly from <data.root>/dataset.yml. policy=oracle | zero give the ceiling
# and the floor. Writes episodes.csv, closed_loop.json, maps/*.png, closed_loop.gif (docs/closed_loop.md).
defaults:
  - paths: default
  - logger: mlflow
  - _self_

task_name: closed_loop
policy: artifact          # artifact | oracle | zero
artifact: null            # an exported artifact: its folder, <name>.ts or manifest.json (python -m seqdeepipc.export)
routes: test              # the split whose routes are walked: train | val | test
episodes: null            # number of episodes; null = one per route; more cycles the routes with new noise
seed: 0                   # seeds the episodes' noise (GNSS, gait, camera); the worlds come from the dataset's seed
out_dir: null             # null = ${out_root}/<artifact name or policy>-<routes>-s<seed>-<timestamp>
out_root: ${paths.log_dir}/closed_loop
data:
  root: ${paths.data_dir}/synthetic   # a dataset written by python -m seqdeepipc.synthetic
fresh:                    # without a dataset: build worlds from a seed as the generator would (seed: null = use data.root)
  seed: null
  routes: 5
  frames: 160
render_size: null         # H x W of the rendered camera (e.g. 360x640 or [360,640]); null = the dataset's camera
torch_threads: null       # torch.set_num_threads for the network (null = torch's default; 1 is often fastest for K frames of a small input)
speed_input: gnss         # gnss: the runtime derives speed from the fixes, as in training; truth: the true speed
episode:                  # seqdeepipc.closed_loop.EpisodeConfig
  goal_radius_m: 1.5
  max_route_deviation_m: 4.0
  timeout_speed_mps: 0.3  # time limit = route length / this + timeout_margin_s
  timeout_margin_s: 15.0
  end_on_collision: true
  walkable_ground: [road, sidewalk, terrain]
  handover: oracle        # oracle walks until the runtime engages (it needs a GNSS heading); none = start from rest
  handover_max_s: 10.0
  sensor_noise: true
penalties:                # score factor per infraction (CARLA driving-score style)
  collision_person: 0.50
  collision_vehicle: 0.60
  collision_static: 0.65
  off_walkable: 0.70
  off_route: 0.70
pictures:
  maps: true              # a top-down map per episode
  gif_episodes: 2         # the first N episodes go into closed_loop.gif (0 = no GIF)
  gif_max_frames: 400
mlflow: true              # log to the artifact's training run when the store has it, else a new run
logger:
  run_name: closed_loop-${policy}

hydra:
  output_subdir: null
  run:
    dir: ${paths.log_dir}/closed_loop/_runs/${now:%Y%m%d-%H%M%S}-${pid:}
  job:
    chdir: false
