# CPO (Achiam et al., ICML 2017): trust-region step from conjugate gradient on the Fisher matrix, the dual
# case analysis with infeasible recovery, backtracking line search (OmniSafe's CPO config: target_kl 0.01,
# cg_iters 15, cg_damping 0.1). Critics and GAE as in PPO.
name: cpo
target_kl: 0.01
cg_iterations: 15
cg_damping: 0.1
