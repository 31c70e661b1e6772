"""Advance an experiment campaign (a grid of runs) within a time budget; rerun to continue where it stopped.

    python -m hcrl_torchrl.cli.campaign campaign=paper_budget hours=2 jobs=2
    python -m hcrl_torchrl.cli.campaign campaign=paper_budget status=true
    python -m hcrl_torchrl.cli.campaign campaign=paper_budget launcher=slurm   # Hydra + submitit
"""

import subprocess

import hydra
from omegaconf import OmegaConf

from pathlib import Path

from hcrl_torchrl.training.campaign import (build_jobs, remaining_seconds, run_campaign, slurm_commands,
                                            status_table, sync_results)


@hydra.main(config_path="../conf", config_name="run_campaign", version_base="1.3")
def main(cfg):
    if cfg.get("campaign_file"):  # +campaign_file=<yaml>: a campaign outside conf/campaign/
        cfg.campaign = OmegaConf.load(cfg.campaign_file)
    if cfg.status:  # the table, and the runs' small files copied to results (for committing partial results)
        root, results = Path(cfg.root).absolute(), Path(cfg.results).absolute()
        jobs = build_jobs(cfg.campaign, root, results=results)
        print(status_table(jobs))
        seconds, unknown = remaining_seconds(jobs)
        print(f"expected still to run (recorded seconds per frame x frames left): {seconds / 3600:.1f} h of one job"
              + (f", and {len(unknown)} unfinished runs with no recorded rate of their method on their task"
                 if unknown else ""))
        print(f"{sync_results(jobs, root, results)} files copied to {cfg.results}")
    elif cfg.launcher == "slurm":
        for command in slurm_commands(cfg):
            print(" ".join(command))
            if not cfg.dry_run:
                subprocess.run(command, check=True)
    elif cfg.launcher == "local":
        run_campaign(cfg)
    else:
        raise ValueError(f"launcher must be local or slurm, got {cfg.launcher!r}")


if __name__ == "__main__":
    main()
