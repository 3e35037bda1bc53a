# mu_min of the same stored Cundall-Strack packings by the exact lp, socp and
# the paper's Monte Carlo at increasing budgets: seconds against error, one
# `benchmarks` row per estimator setting (families plot tradeoff ...).
# Needs the cs_n30 and cs_n128 ensembles in the database (paper_fig4.yaml).
name: stability_tradeoff
kind: pipeline
stages:
  - name: mu_min_tradeoff_n30
    kind: stability
    packings: {experiment: cs_n30, mu: [0.0121, 0.0825, 0.562], limit: 10}
    estimators:
      - lp
      - socp
      - {name: monte_carlo, params: {n_moves: 1000, restarts: 4}}
      - {name: monte_carlo, params: {n_moves: 10000, restarts: 4}}
      - {name: monte_carlo, params: {n_moves: 100000, restarts: 1}}
    reference: 0
    packings_per_unit: 5
    figures: [tradeoff]
  - name: mu_min_tradeoff_n128
    kind: stability
    packings: {experiment: cs_n128, mu: [0.0121, 0.0825, 0.562], limit: 3}
    estimators:
      - lp
      - socp
      - {name: monte_carlo, params: {n_moves: 1000, restarts: 4}}
      - {name: monte_carlo, params: {n_moves: 10000, restarts: 4}}
    reference: 0
    packings_per_unit: 3
    figures: [tradeoff]
