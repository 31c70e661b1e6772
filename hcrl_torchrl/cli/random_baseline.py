"""A uniform-random policy's TAR and cost on a task, with the trained runs' evaluation protocol
(hcrl_torchrl.training.random_baseline): the eval env seeded seed + 10000, eval_episodes episodes.

    python -m hcrl_torchrl.cli.random_baseline env=point_goal1 seed=0
    python -m hcrl_torchrl.cli.campaign campaign=all_tasks   # its first grid: one per task and seed

Takes the PPO script's config (ppo_hlag.yaml: eval_episodes 5, as dsac_hlag.yaml); its training keys are
checked and unused.
"""

import hydra

from hcrl_torchrl.training.random_baseline import evaluate_random


@hydra.main(config_path="../conf", config_name="ppo_hlag", version_base="1.3")
def main(cfg):
    evaluate_random(cfg)


if __name__ == "__main__":
    main()
