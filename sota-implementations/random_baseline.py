"""A uniform-random policy's TAR and cost on a task, with the trained runs' evaluation protocol

    python sota-implementations/random_baseline.py --help

The script of a source checkout; its code and docs are in hcrl_torchrl/cli/random_baseline.py, which an installed wheel runs
as ``python -m hcrl_torchrl.cli.random_baseline``.
"""

from hcrl_torchrl.cli.random_baseline import main

if __name__ == "__main__":
    main()
