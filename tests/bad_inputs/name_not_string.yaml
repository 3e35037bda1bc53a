# expect: name; valid string; 5
name: 5
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
