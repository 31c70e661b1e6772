# LagrangianPPOTrainer (hcrl_torchrl): TorchRL's PPOTrainer whose optimization step is PPOAgent.minibatch_step (the
# scripts' PPO update: per-module Adam optimizers with linear lr schedules, the constraint's actor step, the
# multiplier cadence), with the reward and cost GAE once per batch on the whole batch. The config selecting it sets
# collector, loss_module, replay_buffer (sampler without_replacement, batch_size = the minibatch) and logger (no
# optimizer: the agent's). Defaults: conf/ppo_hlag.yaml's paper preset.
build_seed:              # called first, before Hydra builds any network, buffer or collector
  _target_: hcrl_torchrl.trainers.seed_everything
  seed: ${..seed}
agent:
  constraint: hlag       # hlag | lag
  rho0: 0.9
  adaptive_rho: true
  normalize: false
  actor_lr: 1.0e-4
  actor_lr_end: 1.0e-6
  critic_lr: 3.0e-4
  critic_lr_end: 1.0e-6
  multiplier_lr: 1.0e-5
  multiplier_lr_end: 1.0e-6
  schedule_frames: null  # env steps the schedules decay over (null: total_frames)
resume: true             # with save_trainer_file: continue from it when it exists
_target_: hcrl_torchrl.trainers.make_lagrangian_ppo_trainer
collector: ???
loss_module: ???
replay_buffer: ???
logger: null
optimization_stepper: null   # null: AgentOptimizationStepper (the agent's update)
hooks: []
total_frames: null
frame_skip: 1
optim_steps_per_batch: null  # null: every minibatch of the buffer, each epoch
num_epochs: 10
gamma: 0.99
lmbda: 0.95
clip_grad_norm: true
clip_norm: null
progress_bar: true
seed: null
save_trainer_interval: 10000
log_interval: 1000
save_trainer_file: null
async_collection: false
log_timings: false
auto_log_optim_steps: true
enable_logging: true
log_rewards: true
log_actions: true
log_observations: false
telemetry: standard
done_key: done
terminated_key: terminated
reward_key: reward
episode_reward_key: episode_reward
action_key: action
observation_key: observation
