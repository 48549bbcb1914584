# Huang et al. as in the authors' Seq-DeepIPC baseline: ResNet-50 on early-fused RGB-D (trained from
# scratch), seg U-Net, 3 command-specific control heads.
name: huang
net:
  _target_: seqdeepipc.nets.build_net
  _convert_: all
  name: ${..name}
  variant: ${variant}     # the options the variant sets (nets.registry.variant_switches)
  control_dim: ${control_dim}
