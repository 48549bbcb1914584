# @package _global_
# The fast training path (the quick and demo profiles): each batch is one clip of batch_size consecutive
# windows, so a frame shared by K windows is read, encoded and decoded once (data.clips); perception losses
# count each distinct frame once (perception_frames). compile stays off: on 2 CPU cores torch.compile takes
# minutes before its first step (measured in docs/performance.md); trainer=gpu users may set compile=true.
data:
  clip_windows: ${data.batch_size}
compile: false
