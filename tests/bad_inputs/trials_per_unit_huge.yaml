# expect: trials_per_unit; less than or equal to 100000; 1000000
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 1000000
