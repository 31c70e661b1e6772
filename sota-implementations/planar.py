"""The paper's planar constrained-optimisation benchmark (Sec. 5.1): Lag vs PID-Lag vs H-Lag.

    python sota-implementations/planar.py --help

The script of a source checkout; its code and docs are in hcrl_torchrl/cli/planar.py, which an installed wheel runs
as ``python -m hcrl_torchrl.cli.planar``.
"""

from hcrl_torchrl.cli.planar import main

if __name__ == "__main__":
    main()
