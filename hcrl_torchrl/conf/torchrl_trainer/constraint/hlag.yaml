# HLag: the harmonic actor step (paper Alg. 1), trust region ${rho0}
name: hlag
harmonic: true
