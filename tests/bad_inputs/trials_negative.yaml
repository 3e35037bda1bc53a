# expect: trials; greater than or equal to 1; -5
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: -5
trials_per_unit: 2
