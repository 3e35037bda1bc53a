# expect: seed; greater than or equal to 0; -1
name: small
kind: jamming_ensemble
seed: -1
n: 6
trials: 4
trials_per_unit: 2
