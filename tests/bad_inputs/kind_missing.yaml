# expect: kind; required field is missing; jamming_ensemble
name: small
seed: 3
n: 6
trials: 4
trials_per_unit: 2
