# expect: malformed YAML; line
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
enumerator: {name: jamming
