# The blind policy (nets/blind.py): Seq-DeepIPC's GRU planner and 3 command-specific control heads, the
# GRU's initial state an MLP of the route points, speed and command. No camera input; any seq= trains it
# (the frames are loaded and not read). Opt-in (not in the default study).
name: blind
net:
  _target_: seqdeepipc.nets.build_net
  _convert_: all
  name: ${..name}
  variant: ${variant}     # the options the variant sets (nets.registry.variant_switches): none here
  control_dim: ${control_dim}
  n_waypoints: ${data.n_waypoints}
  control_activation: relu  # the authors' head; sigmoid never dies (docs/variants.md, "Fixes off by default")
  route_point_scale: 1.0  # 10 divides the route points as Seq-DeepIPC's switch does (docs/variants.md)
