# ActionEnergyCost (hcrl_torchrl): a second cost component, the step's actuation energy scale * sum(action^2); the
# env's cost and episode_cost become [..., 2]. With it: models.cost_value.num_costs=2 (DSAC: models.cost_qvalue),
# loss.multiplier.shape=[2] and loss.cost_limit=[d_1,d_2] (docs/torchrl_trainer.md, "Several constraints").
_target_: hcrl_torchrl.envs.ActionEnergyCost
scale: 1.0
