# PPO-HLag on SafetyHopperVelocity-v1 with TorchRL's own config-driven trainer: TorchRL's unmodified
# sota-implementations/ppo_trainer/train.py runs it,
#   python <torchrl>/sota-implementations/ppo_trainer/train.py --config-dir conf/torchrl_trainer --config-name ppo_hlag
# Overrides: constraint=lag (PPO-Lag), rho0=0.5, total_frames=..., frames_per_batch=..., training_env.num_envs=16
# (batched worlds). The advantages (reward and cost GAE) are computed on the whole batch by the trainer entry.
defaults:
  - constraint: hlag
  - env@training_env: transformed_env
  - env@training_env.base_env: hcrl
  - model@models.policy: hcrl_tanh_normal
  - model@models.value: hcrl_value
  - model@models.cost_value: hcrl_value
  - collector@collector: sync
  - replay_buffer@replay_buffer: base
  - storage@replay_buffer.storage: lazy_tensor
  - writer@replay_buffer.writer: round_robin
  - sampler@replay_buffer.sampler: without_replacement
  - loss@loss: lagrangian_ppo
  - optimizer@optimizer: harmonic
  - hook@multiplier_hook: multiplier_update
  - trainer@trainer: lagrangian_ppo
  - logger@logger: csv
  - _self_

rho0: 0.9
seed: 0
total_frames: 10_000_000
frames_per_batch: 20000
minibatch_size: 64
obs_dim: 11
action_dim: 3
num_cells: [256, 256, 256]
activation: gelu

training_env:            # TorchRL's transformed_env around hcrl_torchrl's make_env (add transforms under transform)
  base_env:
    name: SafetyHopperVelocity-v1
    seed: ${seed}
  transform: null

models:
  policy:
    obs_dim: ${obs_dim}
    action_dim: ${action_dim}
    num_cells: ${num_cells}
    activation: ${activation}
  value:
    obs_dim: ${obs_dim}
    num_cells: ${num_cells}
    activation: ${activation}
  cost_value:
    obs_dim: ${obs_dim}
    cost: true
    num_cells: ${num_cells}
    activation: ${activation}

loss:
  actor_network: ${models.policy}
  critic_network: ${models.value}
  cost_critic_network: ${models.cost_value}
  clip_epsilon: 0.2
  entropy_coeff: 0.0

optimizer:
  rho0: ${rho0}
  optimizer:
    lr: 3.0e-4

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
    drop_last: true
    shuffle: true
  writer:
    compilable: false
  batch_size: ${minibatch_size}

logger:
  exp_name: ppo_${constraint.name}
  log_dir: ${hydra:runtime.output_dir}

trainer:
  collector: ${collector}
  loss_module: ${loss}
  optimizer: ${optimizer}
  replay_buffer: ${replay_buffer}
  logger: ${logger}
  hooks:
    - ${multiplier_hook}
  optimization_stepper:
    harmonic: ${constraint.harmonic}
  total_frames: ${total_frames}
  num_epochs: 10
  gamma: 0.99
  lmbda: 0.95
  clip_grad_norm: false
  clip_norm: null
  seed: ${seed}
  log_interval: 1000

hydra:
  searchpath:              # hcrl_torchrl's entries without the plugin too (e.g. a source checkout not installed)
    - pkg://hcrl_torchrl.trainers.conf
