seeds: 100
seed: 0
output_dir: docs/planar
overwrite: true
problems:
- convex
- nonconvex1
- nonconvex2
certify_starts_per_axis: 25
plots: true
protocol:
  iterations: 3000
  lr_x: 0.01
  lr_lambda: 0.005
  lambda0: 0.1
  kp: 1.0
  ki: 0.005
  kd: 0.001
  rho0: 0.9
  adaptive_rho: true
  tol_x: 0.02
  tol_c: 0.01
  box:
  - - -1.0
    - 4.0
  - - -1.0
    - 4.0
