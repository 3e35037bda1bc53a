# expect: n; expected an integer; True
name: small
kind: jamming_ensemble
seed: 3
n: true
trials: 4
trials_per_unit: 2
