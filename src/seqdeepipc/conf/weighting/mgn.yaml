# The authors' MGN exactly as coded (weights barely move; see docs/variants.md).
_target_: seqdeepipc.training.weighting.MGNAsCoded
alpha: 1.5
_partial_: true   # the LightningModule passes the net's tasks
_convert_: all
groups: ${variant.weighting_groups}
