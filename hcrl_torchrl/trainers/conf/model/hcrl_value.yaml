# A state-value critic for LagrangianPPOLoss (cost: true writes state_cost_value).
_target_: hcrl_torchrl.trainers.value_model
obs_dim: ???
cost: false
num_cells: [256, 256, 256]
activation: gelu
