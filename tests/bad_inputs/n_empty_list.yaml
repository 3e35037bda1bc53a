# expect: n; at least 1
name: small
kind: jamming_ensemble
seed: 3
n: []
trials: 4
trials_per_unit: 2
