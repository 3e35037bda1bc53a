# expect: trials_per_unit; GiB in one unit
name: small
kind: jamming_ensemble
seed: 3
n: 4096
trials: 2000
trials_per_unit: 100000
