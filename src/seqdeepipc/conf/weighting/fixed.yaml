# Fixed, equal task weights.
_target_: seqdeepipc.training.weighting.FixedWeights
_partial_: true   # the LightningModule passes the net's tasks
_convert_: all
groups: ${variant.weighting_groups}
