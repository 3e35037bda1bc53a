# expect: not UTF-8 text; byte 0xe9; line 2
name: café
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
