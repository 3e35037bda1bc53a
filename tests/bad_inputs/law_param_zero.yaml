# expect: contact_law.params.kt_ratio; greater than 0
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
mu: 0.1
contact_law: {name: cundall_strack, params: {kt_ratio: 0}}
