# expect: trials; less than or equal to 10000000; 1000000000000
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 1000000000000
trials_per_unit: 2
