# @package _global_
# The fast training path (the quick and demo profiles): at K > 1 each batch is one clip of batch_size
# consecutive windows, so a frame shared by K windows is read, encoded and decoded once (data.clips) and
# perception losses count each distinct frame once (perception_frames); AdamW runs its fused kernel
# (one pass over all parameters: 3x faster than torch's per-parameter loop on 2 CPU cores). compile stays
# off: on 2 CPU cores torch.compile takes minutes before its first step (docs/performance.md); on a GPU
# set compile=true where `make gpu-check` measures it faster.
data:
  clip_windows: ${clip_windows_for:${seq},${data.batch_size}}
  test_batch_size: 20  # 20 consecutive test windows at K = 3 hold 26 distinct frames (60 without sharing)
compile: false
adamw: fused
# deterministic algorithms stay on (repeatable runs), without NaN-filling every new tensor: the fills cost
# about half of a CPU step (docs/performance.md) and change no result
fill_uninitialized_memory: false
