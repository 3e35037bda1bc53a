# expect: name; 1 to 200 characters; ''
name: ''
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
