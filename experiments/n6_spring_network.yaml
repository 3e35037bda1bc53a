# Shen et al., Figs. 1b, 2c and 3: every m = 1 and m = 2 branch of every
# distinct m = 0 packing of N = 6 (the N_s = 20 families of n6_frictionless,
# which must be run first into the same database), mu_min of every branch
# point with the exact LP estimator, and V_m(mu).
#   families run experiments/n6_frictionless.yaml
#   families run experiments/n6_spring_network.yaml
name: n6_spring_network
kind: spring_network
seed: 0
parents: {experiment: n6_frictionless, m: 0, one_per_family: true}
orders: [1, 2]
enumerator:
  name: spring_network
  params:
    solver: direct
    ds: 5.0e-3        # m = 1: pseudo-arclength step (positions, L, lambda)
    # m = 2: (lambda_1, lambda_2) grid spacing.  0.04 runs in ~14 min
    # (serial, ~78k sheet points) and converges the total V_2 to <1%, but
    # under-resolves the small patches where mu_min -> 0: the small-mu slope
    # of V_2^(1/2) needs dlambda = 0.01 (16x the points; docs/spring_network.md).
    dlambda: 4.0e-2
    tension: spring
    metric_box: true
stability: lp
mu_grid: {low: 1.0e-4, high: 10.0, points: 51}
measures: [configuration, parameter]
slope_fit: {mu_low: 1.0e-3, mu_high: 3.0e-2}
figures: [fig1b, fig2c, fig3]
figure_dir: results
