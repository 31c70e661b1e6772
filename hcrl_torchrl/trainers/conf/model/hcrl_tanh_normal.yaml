# The paper's TanhNormal actor (3 x 256 GELU), for LagrangianSACLoss and LagrangianPPOLoss.
_target_: hcrl_torchrl.trainers.tanh_normal_actor
obs_dim: ???
action_dim: ???
num_cells: [256, 256, 256]
activation: gelu         # gelu | tanh | relu
