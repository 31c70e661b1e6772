# A Q critic for LagrangianSACLoss: critic dsac-t (a mean and a std) or sac; cost: true for the cost critic.
_target_: hcrl_torchrl.trainers.qvalue_model
obs_dim: null           # null: read from env_name's specs
env_name: null          # a make_env id (e.g. ${training_env.base_env.name}) the null sizes are read from
action_dim: null
critic: dsac-t
cost: false
num_cells: [256, 256, 256]
activation: gelu
num_costs: 1            # the cost critic's outputs, one per cost component (2 with transform action_energy_cost)
