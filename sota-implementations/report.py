"""Aggregate training runs into the paper's tables (markdown + csv) and figures.

    python sota-implementations/report.py --help

The script of a source checkout; its code and docs are in hcrl_torchrl/cli/report.py, which an installed wheel runs
as ``python -m hcrl_torchrl.cli.report``.
"""

from hcrl_torchrl.cli.report import main

if __name__ == "__main__":
    main()
