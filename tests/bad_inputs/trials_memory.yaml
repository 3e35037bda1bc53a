# expect: trials; GiB of packings; at most 4 GiB
name: small
kind: jamming_ensemble
seed: 3
n: [30, 64]
trials: 1000000
trials_per_unit: 2
mu: [0.001, 0.01, 0.1, 1.0]
contact_law: cundall_strack
