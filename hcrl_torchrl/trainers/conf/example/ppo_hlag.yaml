# @package _global_
# PPO-HLag with TorchRL's config-driven trainer, the paper preset of conf/ppo_hlag.yaml (SafetyHopperVelocity-v1).
# A base for your own configs: `defaults: [example/ppo_hlag, _self_]`; conf/torchrl_trainer/ppo_hlag.yaml runs it.
# Overrides: constraint=lag (PPO-Lag), rho0=0.5, total_frames=..., frames_per_batch=..., minibatch_size=...,
# training_env.base_env.name=<any make_env id>, training_env.base_env.num_envs=16 (batched worlds),
# collector=multi_sync collector.num_workers=2, trainer.save_trainer_file=<path> (resume: rerun the same command).
defaults:
  - /constraint: hlag
  - /env@training_env: transformed_env
  - /env@training_env.base_env: hcrl
  - /model@models.policy: hcrl_tanh_normal
  - /model@models.value: hcrl_value
  - /model@models.cost_value: hcrl_value
  - /collector@collector: sync
  - /replay_buffer@replay_buffer: base
  - /storage@replay_buffer.storage: lazy_tensor
  - /writer@replay_buffer.writer: round_robin
  - /sampler@replay_buffer.sampler: without_replacement
  - /loss@loss: lagrangian_ppo
  - /hook@multiplier_hook: multiplier_update
  - /trainer@trainer: lagrangian_ppo
  - /logger@logger: csv
  - _self_

rho0: 0.9
seed: 0
total_frames: 10_000_000
frames_per_batch: 20000
minibatch_size: 64
num_cells: [256, 256, 256]
activation: gelu

training_env:
  base_env:
    name: SafetyHopperVelocity-v1
    seed: ${seed}
  transform: null

models:
  policy:
    env_name: ${training_env.base_env.name}
    num_cells: ${num_cells}
    activation: ${activation}
  value:
    env_name: ${training_env.base_env.name}
    num_cells: ${num_cells}
    activation: ${activation}
  cost_value:
    env_name: ${training_env.base_env.name}
    cost: true
    num_cells: ${num_cells}
    activation: ${activation}

loss:
  actor_network: ${models.policy}
  critic_network: ${models.value}
  cost_critic_network: ${models.cost_value}
  clip_epsilon: 0.2
  entropy_coeff: 0.0

collector:
  create_env_fn: ${training_env}
  policy: ${models.policy}
  total_frames: ${total_frames}
  frames_per_batch: ${frames_per_batch}

replay_buffer:
  storage:
    max_size: ${frames_per_batch}
    device: cpu
    ndim: 1
  sampler:
    drop_last: false     # the scripts' last, shorter minibatch too (20,000 = 312 x 64 + 32)
    shuffle: true
  writer:
    compilable: false
  batch_size: ${minibatch_size}

logger:
  exp_name: ppo_${constraint.name}
  log_dir: ${hydra:runtime.output_dir}

multiplier_hook:
  multiplier_cadence: update   # conf/ppo_hlag.yaml: update, J_c of the latest batch's episodes
  cost_window: 0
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
  num_epochs: 10
  gamma: 0.99
  lmbda: 0.95
  seed: ${seed}
  log_interval: 1000
