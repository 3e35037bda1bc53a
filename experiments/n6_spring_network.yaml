# Shen et al., Figs. 1b, 2c and 3: every m = 1 and m = 2 branch of every
# distinct m = 0 packing of N = 6 (the N_s = 20 families of n6_frictionless,
# which must be run first into the same database), mu_min of every branch
# point with the exact LP estimator, and V_m(mu).
#   families run experiments/n6_frictionless.yaml
#   families run experiments/n6_spring_network.yaml --executor process --workers 2
# The small-mu behaviour is carried by the zeros of mu_min, which the
# enumerator puts on nodes (docs/spring_network.md, "Zeros of mu_min"): m = 1
# events at the sign changes of dL/ds refined to ds 2^-8 around each, m = 2
# critical points of L covered by fans of 32 + 4 rays and 6 rings.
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
    dlambda: 4.0e-2   # m = 2: (lambda_1, lambda_2) grid; fans resolve the zeros below it
    tension: either   # continue past spring-tension ends while frictionally stable
    events: true
    event_refine: 8
    fans: true
    fan_rays: 32
    fan_rings: 6
    metric_box: true
stability: lp
mu_grid: {low: 1.0e-4, high: 10.0, points: 51}
measures: [configuration, parameter]
slope_fit:
  - {mu_low: 1.0e-4, mu_high: 1.0e-2}
  - {mu_low: 1.0e-4, mu_high: 1.0e-3}
  - {mu_low: 1.0e-3, mu_high: 2.5e-2}
prefactor_mu: 1.0e-3
figures: [fig1b, fig2c, fig3]
figure_dir: results
