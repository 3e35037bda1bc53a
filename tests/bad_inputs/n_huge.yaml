# expect: n; 4 to 4096; 1000000000
name: small
kind: jamming_ensemble
seed: 3
n: 1000000000
trials: 4
trials_per_unit: 2
