# expect: kind; 'jaming'; jamming_ensemble
name: small
kind: jaming
seed: 3
n: 6
trials: 4
trials_per_unit: 2
