# @package _global_
# DSAC-HLag with TorchRL's config-driven trainer, the paper preset of conf/dsac_hlag.yaml (SafetyHopperVelocity-v1).
# A base for your own configs: `defaults: [example/dsac_hlag, _self_]` (found through the hcrl_torchrl search-path
# plugin, or hydra.searchpath: [pkg://hcrl_torchrl.trainers.conf]); conf/torchrl_trainer/dsac_hlag.yaml runs it.
# Overrides: constraint=lag (DSAC-Lag), rho0=0.5, critic=sac (twin Q), total_frames=...,
# training_env.base_env.name=<any make_env id> (obs_dim / action_dim follow from its specs),
# training_env.base_env.num_envs=16, sampler@replay_buffer.sampler=hcrl_prioritized, collector=multi_sync
# collector.num_workers=2, trainer.save_trainer_file=<path> (resume: rerun the same command).
defaults:
  - /constraint: hlag
  - /env@training_env: transformed_env
  - /env@training_env.base_env: hcrl
  - /model@models.policy: hcrl_tanh_normal
  - /model@models.qvalue: hcrl_qvalue
  - /model@models.cost_qvalue: hcrl_qvalue
  - /collector@collector: sync
  - /replay_buffer@replay_buffer: base
  - /storage@replay_buffer.storage: lazy_tensor
  - /writer@replay_buffer.writer: round_robin
  - /sampler@replay_buffer.sampler: random
  - /loss@loss: lagrangian_sac
  - /hook@multiplier_hook: multiplier_update
  - /trainer@trainer: lagrangian_sac
  - /logger@logger: csv
  - _self_

rho0: 0.9                # harmonic trust region (paper default); constraint=lag ignores it
critic: dsac-t           # dsac-t | sac
seed: 0
total_frames: 1_000_000
num_cells: [256, 256, 256]
activation: gelu

training_env:            # TorchRL's transformed_env around hcrl_torchrl's make_env (add transforms under transform)
  base_env:
    name: SafetyHopperVelocity-v1
    seed: ${seed}
  transform: null

models:
  policy:
    env_name: ${training_env.base_env.name}
    num_cells: ${num_cells}
    activation: ${activation}
  qvalue:
    env_name: ${training_env.base_env.name}
    critic: ${critic}
    num_cells: ${num_cells}
    activation: ${activation}
  cost_qvalue:
    env_name: ${training_env.base_env.name}
    critic: ${critic}
    cost: true
    num_cells: ${num_cells}
    activation: ${activation}

loss:
  actor_network: ${models.policy}
  qvalue_network: ${models.qvalue}
  cost_qvalue_network: ${models.cost_qvalue}
  critic: ${critic}
  gamma: 0.99

collector:
  create_env_fn: ${training_env}
  policy: ${models.policy}
  total_frames: ${total_frames}
  frames_per_batch: 1000
  init_random_frames: 10000

replay_buffer:
  storage:
    max_size: 1_000_000
    device: cpu
    ndim: 1
  writer:
    compilable: false
  batch_size: 256

logger:
  exp_name: dsac_${constraint.name}
  log_dir: ${hydra:runtime.output_dir}

multiplier_hook:
  multiplier_cadence: update   # conf/dsac_hlag.yaml: update, J_c over the last 10 episodes
  cost_window: 10
  warmup: false

trainer:
  collector: ${collector}
  loss_module: ${loss}
  replay_buffer: ${replay_buffer}
  logger: ${logger}
  hooks:
    - ${multiplier_hook}
  agent:
    constraint: ${constraint.name}
    rho0: ${rho0}
    adaptive_rho: ${constraint.adaptive_rho}
  total_frames: ${total_frames}
  optim_steps_per_batch: ${collector.frames_per_batch}  # one update per env step, as the paper preset (docs/training.md)
  seed: ${seed}
  log_interval: 1000
