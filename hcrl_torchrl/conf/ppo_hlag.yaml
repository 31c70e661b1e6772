# PPO-HLag and its baselines: python sota-implementations/ppo_hlag.py
#   constraint=none|lag|pid|hlag  -> PPO, PPO-Lag, PPO-PIDLag, PPO-HLag;  preset=quick for a few minutes
defaults:
  - algorithm: ppo
  - env: hopper
  - constraint: hlag
  - logger: csv
  - collector: sync              # TorchRL's parts by group: collector=sync|multi_sync|multi_async,
  - transform: []                # transform=[vec_norm_v2,reward_scaling] (env transforms, in order)
  - preset: paper
  - _self_
  - preset_values@_global_: ${algorithm}_${preset}
  - optional constraint_values@constraint: ${algorithm}_${constraint}_${preset}  # a preset's multiplier settings

rho0: 0.9
seed: 0
total_frames: 10000000     # env steps (paper: 10M on-policy)
schedule_frames: null      # env steps the lr schedules decay over (null: total_frames; e.g. 1M with
                           # total_frames 300k = the first 30% of the paper's run, resumable to 1M)
cost_limit: 0.0
multiplier_cadence: update # when lambda steps: update (every minibatch update, the paper's Algorithm 1) or batch
                           # (once per collected batch); docs/objectives.md, "The multiplier's cadence"
cost_window: 0             # J_c: mean undiscounted cost of the episodes that ended in the latest batch (20 or more
                           # of the current policy's at 20,000 steps); N: of the last N finished episodes
device: auto
resume: null
stop_at: null              # Unix time: checkpoint and stop (resumable) at the first batch after it
frames_per_batch: 20000    # env steps per PPO batch
eval_every: 200000
eval_episodes: 5
checkpoint_every: 1000000
progress_bar: true
agent:
  num_cells: [256, 256, 256]
  activation: gelu         # hidden layers: gelu (paper), tanh or relu
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  epochs: 10
  minibatch_size: 64
  actor_lr: 1e-4
  actor_lr_end: 1e-6
  critic_lr: 3e-4
  critic_lr_end: 1e-6
  compile: false           # the minibatch update as one torch.compile'd graph (ppo_step.CompiledPPOStep; the paper
                           # and omnisafe presets set true, quick false: compiling takes 15-35 s once per process,
                           # then faster updates, docs/training.md); random draws inside it follow inductor's RNG
  cudagraphs: false        # with compile on a CUDA device: the compiled step captured as a CUDA graph
                           # (mode="reduce-overhead"); on another device it says so and runs compiled without
  functional: false        # LagrangianPPOLoss(functional=...): false uses the modules themselves (no parameter
                           # swap per forward; DDP/FSDP-ready), true TorchRL's functional parameters (same updates)

transform: {}              # the env transforms the transform group selected, by name (applied in order)

hydra:
  run:
    dir: outputs/ppo_${constraint.name}/${env.id}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/ppo_${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}_${constraint.name}_${env.id}_rho${rho0}_seed${seed}
  job:
    chdir: false
