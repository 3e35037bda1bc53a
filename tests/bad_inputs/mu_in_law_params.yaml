# expect: contact_law.params.mu; top-level `mu`
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
contact_law: {name: cundall_strack, params: {mu: 0.1}}
