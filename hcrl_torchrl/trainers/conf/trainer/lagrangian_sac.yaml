# LagrangianSACTrainer (hcrl_torchrl): TorchRL's SACTrainer with the HarmonicOptimizationStepper (harmonic: false
# is the plain Lagrangian step) and the multiplier hook (added when `hooks` holds none). The config selecting this
# entry sets collector, loss_module, optimizer, replay_buffer, target_net_updater and logger, as for trainer: sac.
_target_: hcrl_torchrl.trainers.make_lagrangian_sac_trainer
collector: ???
loss_module: ???
optimizer: ???
replay_buffer: ???
target_net_updater: ???
logger: null
optimization_stepper:
  _target_: hcrl_torchrl.trainers.HarmonicOptimizationStepper
  harmonic: true
hooks: []
total_frames: null       # null: the collector's
frame_skip: 1
optim_steps_per_batch: 50
clip_grad_norm: false
clip_norm: null
progress_bar: true
seed: null
save_trainer_interval: 10000
log_interval: 1000
save_trainer_file: null
batch_size: null
async_collection: false
log_timings: false
auto_log_optim_steps: true
enable_logging: true
log_rewards: true
log_actions: true
log_observations: false
done_key: done
terminated_key: terminated
reward_key: reward
episode_reward_key: episode_reward   # make_env's running episode return (TorchRL's default: reward_sum)
action_key: action
observation_key: observation
