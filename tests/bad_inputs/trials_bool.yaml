# expect: trials; expected an integer; True
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: true
trials_per_unit: 2
