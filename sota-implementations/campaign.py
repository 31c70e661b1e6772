"""Advance an experiment campaign (a grid of runs) within a time budget; rerun to continue where it stopped.

    python sota-implementations/campaign.py --help

The script of a source checkout; its code and docs are in hcrl_torchrl/cli/campaign.py, which an installed wheel runs
as ``python -m hcrl_torchrl.cli.campaign``.
"""

from hcrl_torchrl.cli.campaign import main

if __name__ == "__main__":
    main()
