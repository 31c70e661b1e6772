# Advance an experiment campaign: python sota-implementations/campaign.py campaign=paper_budget hours=2 jobs=2
#   starts or resumes every unfinished run of the grid, `jobs` processes with `threads` torch threads each,
#   stops them (checkpointed, resumable) at the deadline; rerun to continue. status=true only prints the table;
#   launcher=slurm submits each grid as a Hydra multirun through the submitit Slurm launcher instead.
defaults:
  - campaign: paper_budget
  - override hydra/job_logging: stdout   # the runner writes nothing of its own: its log is its stdout
  - _self_

hours: 2.0          # wall-clock budget of this session of the campaign
jobs: 2             # runs at a time (one per core)
threads: 1          # torch threads per run (OMP_NUM_THREADS)
root: campaign_runs # run directories (checkpoints, replay buffers, logs): large, not committed
results: docs/results  # the runs' small files (progress.json, eval.json, config.yaml), committed
only: []            # run only these runs: shell patterns on run names or <env id>/<name>, e.g. only='[ppo_*]'
                    # (the status table still lists every run); a pattern that selects no run is refused
status: false       # print the status table, copy the runs' small files to results, and exit
launcher: local     # local | slurm
dry_run: false      # with launcher=slurm: print the commands instead of running them
min_start_s: 120    # no run is started with less than this left before the deadline
fit_margin: 1.15    # a run starts only if fit_margin x its expected time (from the runs' recorded seconds per
                    # frame) fits before the deadline: its checkpoint is not committed, so a run cut by the
                    # session's end would restart in a fresh checkout; 0 starts every run
grace_s: 300        # a run still alive this long after the deadline gets SIGTERM (it checkpoints and exits)
poll_s: 5

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
