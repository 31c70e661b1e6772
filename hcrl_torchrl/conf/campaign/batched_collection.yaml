# Does batched collection change what PPO learns? PPO-Lag on Hopper with env.num_envs=16 (each 2,048-frame
# batch then holds 128 steps of 16 episodes), against campaign=paper_budget's single-env PPO-Lag runs (same
# seeds, budget and overrides). Report both: python sota-implementations/report.py
#   docs/results/paper_budget docs/results/batched_collection --out docs/results/batched_collection/report
name: batched_collection
grids:
  - algorithm: ppo
    envs: [hopper]
    constraints: [lag]
    seeds: [0, 1, 2]
    num_envs: [16]
    total_frames: 1000000
    overrides: [eval_every=50000, checkpoint_every=100000]
