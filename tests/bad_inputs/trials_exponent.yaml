# expect: trials; expected an integer; 1000.0
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 1e3
trials_per_unit: 2
