# expect: trials; greater than or equal to 1; 0
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 0
trials_per_unit: 2
