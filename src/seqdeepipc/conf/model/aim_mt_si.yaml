# AIM-MT on Seq-DeepIPC's inputs (nets/aim_mt_si.py): aim_mt's config, depth early-fused into conv1,
# speed appended to the GRU input. Opt-in (not in the default study).
defaults:
  - aim_mt
  - _self_

name: aim_mt_si
