# expect: minimizer.params.max_steps; expected an integer; True
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
minimizer: {name: fire, params: {max_steps: true}}
