# @package _global_
# The paper's protocol: batch 5, train until early stopping on the unweighted validation total.
data:
  batch_size: 5
trainer:
  max_epochs: -1
