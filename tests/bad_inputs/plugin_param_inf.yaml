# expect: minimizer.params.ftol_abs; finite; inf
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
minimizer: {name: fire, params: {ftol_abs: .inf}}
