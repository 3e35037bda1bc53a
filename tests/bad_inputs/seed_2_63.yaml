# expect: seed; less than or equal to 4611686018427387903; 9223372036854775808
name: small
kind: jamming_ensemble
seed: 9223372036854775808
n: 6
trials: 4
trials_per_unit: 2
