# expect: duplicate key; 'trials' given twice; line 8; first at line 6
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
trials: 5
