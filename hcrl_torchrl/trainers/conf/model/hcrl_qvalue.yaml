# A Q critic for LagrangianSACLoss: critic dsac-t (a mean and a std) or sac; cost: true for the cost critic.
_target_: hcrl_torchrl.trainers.qvalue_model
obs_dim: ???
action_dim: ???
critic: dsac-t
cost: false
num_cells: [256, 256, 256]
activation: gelu
