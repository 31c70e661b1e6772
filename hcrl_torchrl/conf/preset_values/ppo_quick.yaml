# @package _global_
# The README's main job: ~2 minutes on 2 CPU cores, and a policy clearly better than random on
# SafetyHopperVelocity-v1 for PPO-HLag and PPO-Lag over 3 seeds (bench.learning.quick; docs/RESULTS.md).
total_frames: 40000
frames_per_batch: 4000
eval_every: 20000
eval_episodes: 5
checkpoint_every: 20000
agent:
  num_cells: [64, 64]
  epochs: 10
  minibatch_size: 64
  compile: false  # compiling (15-35 s) would be most of this job's update time (6,300 updates of about 2 ms)
