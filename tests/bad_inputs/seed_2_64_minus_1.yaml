# expect: seed; less than or equal to 4611686018427387903; 18446744073709551615
name: small
kind: jamming_ensemble
seed: 18446744073709551615
n: 6
trials: 4
trials_per_unit: 2
