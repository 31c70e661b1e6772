"""PPO-HLag and, by ``constraint=``, PPO, PPO-Lag, PPO-PIDLag and the baselines RCPO, IPO and CPO.

    python -m hcrl_torchrl.cli.ppo_hlag preset=quick

Each collected batch: reward and cost GAE, ``agent.epochs`` passes of minibatch updates (actor by the
harmonic step), then lambda <- lambda + beta (J_c - d) on the batch's finished episodes (see
hcrl_torchrl/training/loop and PPOAgent.train_on_batch; docs/torchrl_pipelines.md writes the same loop
out with TorchRL's pieces).
"""

import hydra

from hcrl_torchrl.training import train


@hydra.main(config_path="../conf", config_name="ppo_hlag", version_base="1.3")
def main(cfg):
    train(cfg, algorithm="ppo")


if __name__ == "__main__":
    main()
