# expect: minimizer.params.dt0; greater than 0; -1
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
minimizer: {name: fire, params: {dt0: -1}}
