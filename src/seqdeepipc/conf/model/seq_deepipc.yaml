# Seq-DeepIPC (the authors' rb15): EfficientNet-B0 RGB encoder, seg + depth heads, BEV from GT points
# and predicted seg, EfficientNet-B0 BEV encoder, GRU planner, 3 command-specific control heads.
name: seq_deepipc
net:
  _target_: seqdeepipc.nets.build_net
  _convert_: all
  name: ${..name}
  variant: ${variant}     # the options the variant sets (nets.registry.variant_switches)
  control_dim: ${control_dim}
  n_waypoints: ${data.n_waypoints}
  pretrained: false        # true: torchvision ImageNet weights (needs internet once) or a local weights file path
  control_activation: relu  # the authors' head; sigmoid never dies (docs/variants.md, "Fixes off by default")
  route_point_scale: 1.0  # as coded; 10 puts map route points (tens of metres away) in the GRU's range (docs/variants.md)
  fusion_pool: gap  # as coded (global average pool); flatten keeps where things are in the f8 map (docs/variants.md)
  bev_rows: ${data.input_size[0]}   # the authors' BEV has the image's size (zeros_like(seg))
  bev_cols: ${data.input_size[1]}
