# expect: name; starting with a letter or digit; '-x'
name: '-x'
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
