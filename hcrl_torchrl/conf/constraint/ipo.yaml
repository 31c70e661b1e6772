# IPO (Liu, Ding and Liu, AAAI 2020): the log barrier -kappa log(d - J_c) on the PPO objective, i.e. the
# cost surrogate weighted by kappa / (d - J_c), clipped to max_value (OmniSafe's IPO: kappa 0.01,
# penalty_max 1.0). Needs cost_limit > 0 to be meaningful: at d = 0 the weight sits at max_value.
name: ipo
kappa: 0.01
max_value: 1.0
