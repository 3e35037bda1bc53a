# expect: n; 4 to 4096; 8192
name: small
kind: jamming_ensemble
seed: 3
n: 8192
trials: 4
trials_per_unit: 2
