# LagrangianPPOLoss (hcrl_torchrl): clipped PPO (TorchRL's ClipPPOLoss) with a cost critic and a cost surrogate.
# Entries: loss_objective, loss_entropy, loss_critic, loss_critic_cost, loss_objective_penalty (lambda x the cost
# surrogate); objective_cost (the unscaled cost surrogate, g_c), lagrange. Advantages: trainer lagrangian_ppo
# computes the reward and cost GAE on the whole batch (loss.compute_advantages).
_target_: hcrl_torchrl.LagrangianPPOLoss
actor_network: ???
critic_network: ???
cost_critic_network: ???
multiplier:
  _target_: hcrl_torchrl.LagrangeMultiplier
  initial_value: 0.1
  lr: 1.0e-5
  max_value: 20.0
  activation: softplus
  shape: []              # [K]: one multiplier per cost component (transform action_energy_cost: [2])
cost_limit: 0.0
cost_gamma: 0.99
cost_lmbda: 0.95
normalize_cost_advantage: center
clip_epsilon: 0.2
entropy_coeff: 0.0
critic_coeff: 1.0
normalize_advantage: true
functional: false
