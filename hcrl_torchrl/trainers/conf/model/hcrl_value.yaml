# A state-value critic for LagrangianPPOLoss (cost: true writes state_cost_value).
_target_: hcrl_torchrl.trainers.value_model
obs_dim: null           # null: read from env_name's specs
env_name: null          # a make_env id (e.g. ${training_env.base_env.name}) the null sizes are read from
cost: false
num_cells: [256, 256, 256]
activation: gelu
num_costs: 1            # the cost critic's outputs, one per cost component (2 with transform action_energy_cost)
