# expect: duplicate key; 'dt0' given twice
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
minimizer:
  name: fire
  params:
    dt0: 0.1
    dt0: 0.2
