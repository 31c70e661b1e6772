"""DSAC-HLag (paper Alg. 1 on DSAC-T) and, by ``constraint=``, DSAC, DSAC-Lag and DSAC-PIDLag.

    python sota-implementations/dsac_hlag.py --help

The script of a source checkout; its code and docs are in hcrl_torchrl/cli/dsac_hlag.py, which an installed wheel runs
as ``python -m hcrl_torchrl.cli.dsac_hlag``.
"""

from hcrl_torchrl.cli.dsac_hlag import main

if __name__ == "__main__":
    main()
