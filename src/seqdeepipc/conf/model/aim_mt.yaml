# AIM-MT as in the authors' Seq-DeepIPC baseline: ResNet-34, seg + depth U-Nets, GRU waypoints;
# control comes from the PID half of the controller (no learned control head).
name: aim_mt
net:
  _target_: seqdeepipc.nets.build_net
  _convert_: all
  name: ${..name}
  variant: ${variant}     # the options the variant sets (nets.registry.variant_switches)
  control_dim: ${control_dim}
  n_waypoints: ${data.n_waypoints}
  pretrained: false
