# The paper's TanhNormal actor (3 x 256 GELU), for LagrangianSACLoss and LagrangianPPOLoss.
_target_: hcrl_torchrl.trainers.tanh_normal_actor
obs_dim: null           # null: read from env_name's specs
env_name: null          # a make_env id (e.g. ${training_env.base_env.name}) the null sizes are read from
action_dim: null
num_cells: [256, 256, 256]
activation: gelu         # gelu | tanh | relu
