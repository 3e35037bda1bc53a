# expect: store_contact_forces; valid boolean
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
store_contact_forces: maybe
