# expect: minimizer.params.dt; unknown key; dt0
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
minimizer: {name: fire, params: {dt: 0.1}}
