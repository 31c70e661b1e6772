"""DSAC-HLag (paper Alg. 1 on DSAC-T) and, by ``constraint=``, DSAC, DSAC-Lag and DSAC-PIDLag.

    python -m hcrl_torchrl.cli.dsac_hlag preset=quick
    python -m hcrl_torchrl.cli.dsac_hlag -m rho0=0.1,0.5,0.9 env=halfcheetah

Each collected batch goes to the replay buffer; after the random warm-up, one DSAC-T iteration per
``frames_per_update`` frames (critics every iteration; actor by the harmonic step, temperature and targets
every ``agent.policy_delay``-th); then lambda <- lambda + beta (J_c - d) on the batch's finished episodes
(see hcrl_torchrl/training/loop and SACAgent.train_on_batch; docs/torchrl_pipelines.md writes the same
loop out with TorchRL's pieces).
"""

import hydra

from hcrl_torchrl.training import train


@hydra.main(config_path="../conf", config_name="dsac_hlag", version_base="1.3")
def main(cfg):
    train(cfg, algorithm="dsac")


if __name__ == "__main__":
    main()
