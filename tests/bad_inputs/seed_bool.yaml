# expect: seed; expected an integer; False
name: small
kind: jamming_ensemble
seed: false
n: 6
trials: 4
trials_per_unit: 2
