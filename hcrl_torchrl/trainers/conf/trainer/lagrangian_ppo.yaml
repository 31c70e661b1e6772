# LagrangianPPOTrainer (hcrl_torchrl): TorchRL's PPOTrainer whose advantage pass is the loss's reward and cost GAE
# on the whole batch (loss.compute_advantages, each epoch before minibatching), with the HarmonicOptimizationStepper
# and the multiplier hook. The config selecting it sets collector, loss_module, optimizer, replay_buffer
# (sampler without_replacement, batch_size = the minibatch) and logger, as for trainer: ppo.
_target_: hcrl_torchrl.trainers.make_lagrangian_ppo_trainer
collector: ???
loss_module: ???
optimizer: ???
replay_buffer: ???
logger: null
optimization_stepper:
  _target_: hcrl_torchrl.trainers.HarmonicOptimizationStepper
  harmonic: true
hooks: []
total_frames: null
frame_skip: 1
optim_steps_per_batch: null  # null: every minibatch of the buffer, each epoch
num_epochs: 10
gamma: 0.99
lmbda: 0.95
lr_scheduler: null
target_net_updater: null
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
