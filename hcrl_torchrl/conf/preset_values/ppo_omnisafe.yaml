# @package _global_
# OmniSafe 0.5 PPOLag / CPPOPID (omnisafe/configs/on-policy/PPOLag.yaml, CPPOPID.yaml): cost limit 25, lambda
# stepped once per 20,000-step epoch (our batch) on the mean cost of the last 100 finished episodes (window_lens).
cost_limit: 25.0
multiplier_cadence: batch
cost_window: 100
agent:
  compile: true   # as the paper preset (docs/training.md)
