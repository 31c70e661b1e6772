algorithm:
  name: ppo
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
preset: {}
rho0: 0.9
seed: 1
total_frames: 1000000
schedule_frames: 10000000
cost_limit: 25
multiplier_cadence: update
cost_window: 0
device: auto
resume: null
stop_at: 1798156445
frames_per_batch: 20000
eval_every: 100000
eval_episodes: 5
checkpoint_every: 100000
progress_bar: false
agent:
  num_cells:
  - 256
  - 256
  - 256
  activation: gelu
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  epochs: 10
  minibatch_size: 64
  actor_lr: 0.0001
  actor_lr_end: 1.0e-06
  critic_lr: 0.0003
  critic_lr_end: 1.0e-06
  compile: true
  cudagraphs: false
  functional: false
transform: {}
