# LagrangianSACLoss (hcrl_torchrl): SAC-Lag with the DSAC-T critic (critic: dsac-t, DSAC-HLag's) or twin Q (sac).
# The networks are set by the config that selects this entry (e.g. ${models.policy}); the critics must match
# `critic` (model: hcrl_qvalue with the same critic). Entries: loss_actor, loss_actor_penalty (lambda x the cost
# objective), loss_qvalue, loss_qvalue_cost, loss_alpha; actor_cost (the unscaled cost objective, g_c), lagrange.
_target_: hcrl_torchrl.LagrangianSACLoss
actor_network: ???
qvalue_network: ???
cost_qvalue_network: ???
multiplier:
  _target_: hcrl_torchrl.LagrangeMultiplier
  initial_value: 0.1     # paper Table 8: lambda0 0.1, SoftPlus, max 20, beta1 1e-5
  lr: 1.0e-5
  max_value: 20.0
  activation: softplus
  shape: []              # [K]: one multiplier per cost component (transform action_energy_cost: [2])
cost_limit: 0.0
critic: dsac-t
num_qvalue_nets: 2
num_cost_qvalue_nets: null
gamma: 0.99
cost_gamma: null
alpha_init: null
target_entropy: auto
cost_reduction: max
delay_actor: null
delay_qvalue: true
tau_b: 0.005
loss_function: l2
