# LagrangianSACTrainer (hcrl_torchrl): TorchRL's SACTrainer whose optimization step is SACAgent.gradient_step (the
# scripts' DSAC-T update: per-module Adam optimizers with linear lr schedules, policy delay, the constraint's actor
# step, the multiplier cadence); every collected batch is stored, the warm-up's too; prioritized replay updates its
# priorities. The config selecting it sets collector, loss_module, replay_buffer and logger (no optimizer, no
# target_net_updater: the agent's). Defaults: conf/dsac_hlag.yaml's paper preset.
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
  alpha_lr: 3.0e-4
  tau: 0.005
  policy_delay: 2        # actor, temperature and targets every 2nd update
  multiplier_lr: 1.0e-5  # the multiplier's step size, linear to multiplier_lr_end
  multiplier_lr_end: 1.0e-6
  schedule_frames: null  # env steps the schedules decay over (null: total_frames)
resume: true             # with save_trainer_file: continue from it when it exists
_target_: hcrl_torchrl.trainers.make_lagrangian_sac_trainer
collector: ???
loss_module: ???
replay_buffer: ???
logger: null
optimization_stepper: null   # null: AgentOptimizationStepper (the agent's update)
hooks: []
total_frames: null       # null: the collector's
frame_skip: 1
optim_steps_per_batch: 1000  # one update per env step at 1,000 frames per batch (the paper preset)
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
