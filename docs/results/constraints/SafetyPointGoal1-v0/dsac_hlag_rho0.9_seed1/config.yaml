algorithm:
  name: dsac
env:
  id: SafetyPointGoal1-v0
  num_envs: 1
  backend: native
constraint:
  name: hlag
  lambda0: 0.1
  lr: 1.0e-05
  lr_end: 1.0e-06
  activation: softplus
  optimizer: sgd
  max_value: 20.0
  adaptive_rho: true
  normalize: false
  inactive_step: harmonic
logger:
  backend: csv
  project: hcrl_torchrl
  mode: offline
collector:
  _target_: torchrl.collectors.Collector
replay_buffer:
  storage:
    _target_: torchrl.data.LazyTensorStorage
    max_size: 1000000
    device: null
  sampler:
    _target_: torchrl.data.RandomSampler
  _target_: torchrl.data.ReplayBuffer
  batch_size: 256
preset: {}
rho0: 0.9
seed: 1
total_frames: 100000
schedule_frames: 1000000
cost_limit: 25
multiplier_cadence: update
cost_window: 10
device: auto
resume: null
stop_at: 1798167445
frames_per_batch: 1000
frames_per_update: 1
init_random_frames: 10000
multiplier_warmup: false
eval_every: 10000
eval_episodes: 5
checkpoint_every: 25000
progress_bar: false
agent:
  critic: dsac-t
  num_cost_qvalue_nets: null
  num_cells:
  - 256
  - 256
  - 256
  activation: gelu
  gamma: 0.99
  tau: 0.005
  policy_delay: 2
  batch_size: null
  buffer_size: null
  actor_lr: 0.0001
  actor_lr_end: 1.0e-06
  critic_lr: 0.0003
  critic_lr_end: 1.0e-06
  alpha_lr: 0.0003
  compile: false
transform: {}
