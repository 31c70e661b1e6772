# DSAC-HLag and its baselines (paper Alg. 1 on DSAC-T): python sota-implementations/dsac_hlag.py
#   constraint=none|lag|pid|hlag  -> DSAC, DSAC-Lag, DSAC-PIDLag, DSAC-HLag
#   -m rho0=0.1,0.5,0.9           -> the paper's rho ablation as a sweep;  preset=quick for a few minutes
defaults:
  - algorithm: dsac
  - env: hopper
  - constraint: hlag
  - logger: csv
  - collector: sync              # TorchRL's parts by group: collector=sync|multi_sync|multi_async,
  - replay_buffer/storage: lazy_tensor   # replay_buffer/storage=lazy_tensor|lazy_memmap,
  - replay_buffer/sampler: random        # replay_buffer/sampler=random|prioritized,
  - transform: []                # transform=[vec_norm_v2,reward_scaling] (env transforms, in order)
  - preset: paper
  - _self_
  - preset_values@_global_: ${algorithm}_${preset}
  - optional constraint_values@constraint: ${algorithm}_${constraint}_${preset}  # a preset's multiplier settings

rho0: 0.9                  # harmonic trust region (paper default 0.9)
seed: 0
total_frames: 1000000      # env steps (paper: 1M off-policy)
schedule_frames: null      # env steps the lr schedules decay over (null: total_frames; e.g. 1M with
                           # total_frames 300k = the first 30% of the paper's run, resumable to 1M)
cost_limit: 0.0            # d (paper main tables: 0)
multiplier_cadence: update # when lambda steps: update (every gradient update, the paper's Algorithm 1) or batch
                           # (once per collected batch); docs/objectives.md, "The multiplier's cadence"
cost_window: 10            # J_c: mean undiscounted cost of the last 10 finished training episodes (0: of the
                           # latest batch's, which may end none of a 1,000-step episode)
device: auto               # cuda when available
resume: null               # a run dir to continue
stop_at: null              # Unix time: checkpoint and stop (resumable) at the first batch after it
frames_per_batch: 1000     # env steps collected between rounds of updates
frames_per_update: 1       # env steps per gradient update: 1, so the paper's 1M env steps are 1M updates (the
                           # DSAC-T reference collects 20 per update; measured choice: docs/training.md)
init_random_frames: 10000  # warm-up with random actions
multiplier_warmup: false   # true: also update lambda on the random warm-up's episodes (paper Alg. 1: no)
eval_every: 10000
eval_episodes: 5
checkpoint_every: 50000
progress_bar: true
agent:
  critic: dsac-t           # or sac (twin Q)
  num_cost_qvalue_nets: null  # cost critics (null: as many as the reward critics, 2; OmniSafe's SAC-Lag has 1)
  num_cells: [256, 256, 256]
  activation: gelu         # hidden layers: gelu (paper), tanh or relu
  gamma: 0.99
  tau: 0.005
  policy_delay: 2          # actor, alpha and targets every 2nd iteration
  batch_size: null         # deprecated: replay_buffer.batch_size
  buffer_size: null        # deprecated: replay_buffer.storage.max_size
  actor_lr: 1e-4
  actor_lr_end: 1e-6
  critic_lr: 3e-4
  critic_lr_end: 1e-6
  alpha_lr: 3e-4
  compile: false           # torch.compile the critic loss (about 20 s of compiling, then 1.1-1.2x faster updates)

replay_buffer:             # TorchRL's ReplayBuffer; storage and sampler from their groups
  _target_: torchrl.data.ReplayBuffer
  batch_size: 256

transform: {}              # the env transforms the transform group selected, by name (applied in order)

hydra:
  run:
    dir: outputs/dsac_${constraint.name}/${env.id}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/dsac_${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}_${constraint.name}_${env.id}_rho${rho0}_seed${seed}
  job:
    chdir: false
