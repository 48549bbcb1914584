# Huang et al. on Seq-DeepIPC's inputs (nets/huang_si.py): huang's config, route points and speed
# appended to the pooled latent before the command heads. Opt-in (not in the default study).
defaults:
  - huang
  - _self_

name: huang_si
