# expect: mu; twice
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
mu: [0.1, 0.1]
contact_law: cundall_strack
