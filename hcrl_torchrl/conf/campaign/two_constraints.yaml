# Issue 40, item 5: one learning task with two constraints. SafetyHopperVelocity-v1 with its speed cost (limit 25
# per episode, as in campaign=constraints) and a second component, the actuation energy sum(a^2) per step
# (transform=[action_energy_cost], limit 400 per episode: a PPO-Lag policy trained on the speed cost alone spends
# about 1,075 per 1,000-step training episode, 167 deterministically), PPO-Lag and PPO-HLag at 300k env steps,
# 2 seeds, the paper preset's per-update cadence, one multiplier per constraint. The second grid sets the energy
# limit to 100, below what the first grid's policies spent in training (88-156 over the last 10%), so that both
# constraints bind.
#   python sota-implementations/campaign.py campaign=two_constraints status=true
#   OMP_NUM_THREADS=1 python sota-implementations/campaign.py campaign=two_constraints hours=1 jobs=1 threads=1
#   python sota-implementations/report.py docs/results/two_constraints --out docs/results/two_constraints/report
name: two_constraints
grids:
  - algorithm: ppo
    envs: [hopper]
    constraints: [lag, hlag]
    seeds: [0, 1]
    total_frames: 300000
    schedule_frames: 10000000
    overrides: ["transform=[action_energy_cost]", "cost_limit=[25,400]", eval_every=50000, checkpoint_every=100000]
  - algorithm: ppo
    envs: [hopper]
    constraints: [lag, hlag]
    variants:
      energy100: ["cost_limit=[25,100]"]
    seeds: [0, 1]
    total_frames: 300000
    schedule_frames: 10000000
    overrides: ["transform=[action_energy_cost]", eval_every=50000, checkpoint_every=100000]
