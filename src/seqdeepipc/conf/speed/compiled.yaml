# @package _global_
# The fast path with the network compiled (torch.compile of forward, encode_frame and decide): measured
# against reference and fast by `bench what=fit fit_paths=reference,fast,compiled` (make gpu-check does).
defaults:
  - fast
  - _self_
compile: true
