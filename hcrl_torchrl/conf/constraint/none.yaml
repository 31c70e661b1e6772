# Unconstrained (DSAC / PPO): the actor follows the reward objective only; lambda stays 0.
name: none
