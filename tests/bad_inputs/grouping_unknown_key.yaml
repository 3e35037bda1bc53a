# expect: grouping.tol; unknown key; phi_tol, spectrum_tol
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
grouping: {tol: 1.0e-6}
