# expect: n; expected an integer; 6.0
name: small
kind: jamming_ensemble
seed: 3
n: 6.0
trials: 4
trials_per_unit: 2
