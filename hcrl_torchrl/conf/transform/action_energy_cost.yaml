# @package transform.action_energy_cost
# A second cost component: the step's actuation energy scale * sum(action^2) (hcrl_torchrl.envs.ActionEnergyCost),
# so the env's cost is [..., 2] and PPO-Lag / PPO-PIDLag / PPO-HLag carry two constraints: give
# cost_limit=[d_env,d_energy] (or one number for both). Applied to the evaluation env too (eval.json "costs").
_target_: hcrl_torchrl.envs.ActionEnergyCost
scale: 1.0
