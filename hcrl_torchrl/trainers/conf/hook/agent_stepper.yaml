# AgentOptimizationStepper (hcrl_torchrl): each Trainer optimization step is the agent's own update
# (SACAgent.gradient_step / PPOAgent.minibatch_step) and, with a prioritized sampler, the priority update; the
# trainer entries lagrangian_sac / lagrangian_ppo use it by default.
_target_: hcrl_torchrl.trainers.AgentOptimizationStepper
