# @package _global_
total_frames: 6000
frames_per_batch: 1000
eval_every: 3000
eval_episodes: 2
checkpoint_every: 3000
agent:
  num_cells: [64, 64]
  epochs: 4
  minibatch_size: 250
