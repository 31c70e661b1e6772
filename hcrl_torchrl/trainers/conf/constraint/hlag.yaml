# HLag: the harmonic actor step (paper Alg. 1) with trust region rho0 and the adaptive rho of App. B.4
name: hlag
adaptive_rho: true
