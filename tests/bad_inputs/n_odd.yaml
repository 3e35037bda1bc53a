# expect: n; even; 4 to 4096; 7
name: small
kind: jamming_ensemble
seed: 3
n: 7
trials: 4
trials_per_unit: 2
