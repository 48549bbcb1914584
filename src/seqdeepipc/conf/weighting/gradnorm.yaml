# True GradNorm (Chen et al. 2018; the compact-perception version of MGN): weights really adapt.
_target_: seqdeepipc.training.weighting.GradNorm
alpha: 1.5
lr: 0.1
_partial_: true   # the LightningModule passes the net's tasks
_convert_: all
groups: ${variant.weighting_groups}
