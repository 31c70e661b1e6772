# Issue 37: constraints that bind. Cost limit d = 25 (OmniSafe's benchmark limit) with the paper preset's
# multiplier cadence (lambda stepped in every gradient update, Algorithm 1; docs/objectives.md), against
# OmniSafe 0.5's published tables. The runner takes the grids in this file's order (within a grid: by seed), so
# every stop leaves a consistent partial table:
#   0. the random policy on both tasks (the eval envs of seeds 0 and 1)
#   1. Hopper, PPO-Lag / PPO-PIDLag / PPO-HLag, 1M env steps, 2 seeds
#   2. Hopper, DSAC-Lag / DSAC-PIDLag / DSAC-HLag, one update per env step, 100k env steps, 2 seeds
#   3. PointGoal1, PPO-Lag / PPO-PIDLag / PPO-HLag, 1M env steps, 2 seeds
#   4. PointGoal1, DSAC-Lag / DSAC-HLag, 100k env steps, 2 seeds
#   5. the controls: PPO-Lag and DSAC-Lag on both tasks with the per-batch cadence (0.1's), same limit, seed 0
#   6. the paper's own setting (d = 0) with the per-update cadence: DSAC-Lag / DSAC-HLag on Hopper, 2 seeds
#   7. the harmonic step where the constraint does not bind: HalfCheetah (cost 0 in every all_tasks run), d = 0,
#      PPO-HLag with the paper's step against the variant that takes the Lagrangian direction while J_c <= d
#      (constraint.inactive_step=lagrangian), and PPO-Lag, 300k env steps, 2 seeds
# As in all_tasks, the lr and multiplier-rate schedules decay over the paper's budgets (schedule_frames).
#   python sota-implementations/campaign.py campaign=constraints status=true
#   OMP_NUM_THREADS=1 python sota-implementations/campaign.py campaign=constraints hours=2 jobs=1 threads=1
#   python sota-implementations/report.py docs/results/constraints --out docs/results/constraints/report
name: constraints
grids:
  - algorithm: random      # 0
    envs: [hopper, point_goal1]
    seeds: [0, 1]
  - algorithm: ppo         # 1
    envs: [hopper]
    constraints: [lag, pid, hlag]
    seeds: [0, 1]
    total_frames: 1000000
    schedule_frames: 10000000
    overrides: [cost_limit=25, eval_every=100000, checkpoint_every=100000]
  - algorithm: dsac        # 2
    envs: [hopper]
    constraints: [lag, pid, hlag]
    seeds: [0, 1]
    total_frames: 100000
    schedule_frames: 1000000
    overrides: [cost_limit=25, frames_per_update=1, checkpoint_every=25000]
  - algorithm: ppo         # 3
    envs: [point_goal1]
    constraints: [lag, pid, hlag]
    seeds: [0, 1]
    total_frames: 1000000
    schedule_frames: 10000000
    overrides: [cost_limit=25, eval_every=100000, checkpoint_every=100000]
  - algorithm: dsac        # 4
    envs: [point_goal1]
    constraints: [lag, hlag]
    seeds: [0, 1]
    total_frames: 100000
    schedule_frames: 1000000
    overrides: [cost_limit=25, frames_per_update=1, checkpoint_every=25000]
  - algorithm: ppo         # 5: controls, PPO
    envs: [hopper, point_goal1]
    constraints: [lag]
    variants:
      per_batch: [multiplier_cadence=batch]
    seeds: [0]
    total_frames: 1000000
    schedule_frames: 10000000
    overrides: [cost_limit=25, eval_every=100000, checkpoint_every=100000]
  - algorithm: dsac        # 5: controls, DSAC (the per-batch cadence on the batch's own episodes, as in 0.1)
    envs: [hopper, point_goal1]
    constraints: [lag]
    variants:
      per_batch: [multiplier_cadence=batch, cost_window=0]
    seeds: [0]
    total_frames: 100000
    schedule_frames: 1000000
    overrides: [cost_limit=25, frames_per_update=1, checkpoint_every=25000]
  - algorithm: dsac        # 6: d = 0, the paper's main setting, with the per-update cadence
    envs: [hopper]
    constraints: [lag, hlag]
    variants:
      d0: [cost_limit=0]
    seeds: [0, 1]
    total_frames: 100000
    schedule_frames: 1000000
    overrides: [frames_per_update=1, checkpoint_every=25000]
  - algorithm: ppo         # 7: the harmonic step while the constraint is inactive
    envs: [halfcheetah]
    constraints: [hlag]
    variants:
      paper_step: [constraint.inactive_step=harmonic]
      lag_when_inactive: [constraint.inactive_step=lagrangian]
    seeds: [0, 1]
    total_frames: 300000
    schedule_frames: 10000000
    overrides: [eval_every=50000, checkpoint_every=100000]
  - algorithm: ppo         # 7: PPO-Lag beside them, same cadence
    envs: [halfcheetah]
    constraints: [lag]
    seeds: [0, 1]
    total_frames: 300000
    schedule_frames: 10000000
    overrides: [eval_every=50000, checkpoint_every=100000]
