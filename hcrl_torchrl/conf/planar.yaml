# The paper's planar experiment (Sec. 5.1, Table 1, Fig. 3): python sota-implementations/planar.py
# Every protocol value is the same for all three methods (lag, pid, hlag); see docs/planar.md.
seeds: 100                 # number of starting points (drawn uniformly from protocol.box)
seed: 0                    # RNG seed of the starting points
output_dir: outputs/planar
overwrite: false           # refuse to replace an existing results.json unless true
problems: [convex, nonconvex1, nonconvex2]
certify_starts_per_axis: 25  # SLSQP multi-start grid used to certify each global optimum
plots: true
protocol:
  iterations: 3000         # iteration budget
  lr_x: 0.01               # primal step size
  lr_lambda: 0.005         # naive multiplier step (= PID k_i)
  lambda0: 0.1
  kp: 1.0                  # PID gains (paper, planar)
  ki: 0.005
  kd: 0.001
  rho0: 0.9                # H-Lag trust region (paper default) with the adaptive rho of App. B.4
  adaptive_rho: true
  tol_x: 0.02              # success: within tol_x of a certified global minimiser
  tol_c: 0.01              # and constraint violation at most tol_c
  box: [[-1.0, 4.0], [-1.0, 4.0]]

hydra:
  run:
    dir: ${output_dir}
  sweep:
    dir: multirun/planar
    subdir: ${hydra.job.num}
  job:
    chdir: false
