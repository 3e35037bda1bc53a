# expect: estimators.0.params.n_moves; less than or equal to 100000000
name: stab
kind: stability
packings: {experiment: x}
estimators: [{name: monte_carlo, params: {n_moves: 1000000000000}}]
