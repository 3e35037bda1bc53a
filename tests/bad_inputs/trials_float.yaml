# expect: trials; expected an integer; 4.5
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4.5
trials_per_unit: 2
