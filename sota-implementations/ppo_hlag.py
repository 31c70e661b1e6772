"""PPO-HLag and, by ``constraint=``, PPO, PPO-Lag, PPO-PIDLag and the baselines RCPO, IPO and CPO.

    python sota-implementations/ppo_hlag.py --help

The script of a source checkout; its code and docs are in hcrl_torchrl/cli/ppo_hlag.py, which an installed wheel runs
as ``python -m hcrl_torchrl.cli.ppo_hlag``.
"""

from hcrl_torchrl.cli.ppo_hlag import main

if __name__ == "__main__":
    main()
