# Speed against accuracy for the quick start's chain (Cundall-Strack packings
# at N = 12 and 24 over five mu, mu_min of 20 of them, the power-series fit at
# N = 12 in both countings and <z(mu)> predicted at N = 24), one knob at a
# time, on the same seeds. The first setting is the reference (the most
# accurate); every other one is compared with it, observable by observable
# (phi_J, <z>, P_m, the rattler fraction per mu, mu_min, the fitted delta, the
# predicted <z>) and partner by partner (the packing made from the same
# initial state). Results: docs/tradeoffs.md. FIRE against damped MD is in
# jamming_tradeoff.yaml (frictionless): with friction, damped MD (dt 0.1,
# gamma 0.3) took 51 CPU s for one unit of 20 N = 24 packings at mu = 1 and
# more than 14 CPU min for the next (FIRE: 1-2 s each).
#   families run experiments/tradeoff_chain.yaml --executor process --workers 2
name: tradeoff_chain
kind: tradeoff
base:
  name: chain
  kind: pipeline
  stages:
    - name: cs
      kind: jamming_ensemble
      seed: 2
      n: [12, 24]
      mu: [0.001, 0.01, 0.1, 1.0, 10.0]
      trials: 40
      trials_per_unit: 20
      contact_law: cundall_strack
      minimizer: fire
    - name: mm
      kind: stability
      packings: {experiment: cs, n: 24, mu: [0.01, 0.1], limit: 10}
      estimators: [lp]
      packings_per_unit: 10
    - name: fit
      kind: probability_fit
      ensemble: {experiment: cs, n: 12}
      model: {name: power_series, params: {c_m: exponential, counting: backbone}}
    - name: z
      kind: z_prediction
      fits: [fit]
      ensembles: [{experiment: cs, n: 12}, {experiment: cs, n: 24}]
      backbone_inputs: [rattler_fraction]
settings:
  - label: "reference: FIRE ftol 1e-7"
    set: [cs.minimizer.params.ftol=1.0e-7]
  - label: "default: FIRE ftol 1e-5"
    default: true
  - label: "FIRE ftol 1e-3"
    set: [cs.minimizer.params.ftol=1.0e-3]
  - label: "V/N window 1e-12..2e-12"
    set: [cs.enumerator.params.v_low=1.0e-12, cs.enumerator.params.v_high=2.0e-12]
  - label: "V/N window 1e-8..2e-8"
    set: [cs.enumerator.params.v_low=1.0e-8, cs.enumerator.params.v_high=2.0e-8]
  - label: "first dphi 1e-2"
    set: [cs.enumerator.params.dphi=1.0e-2]
  - label: "20 trials per mu"
    set: [cs.trials=20]
  - label: "lp rtol 1e-4"
    set: [cs.minimizer.params.ftol=1.0e-7, "mm.estimators=[{name: lp, params: {rtol: 1.0e-4}}]"]   # the reference packings
  - label: "Monte Carlo 1e3 moves"
    set: [cs.minimizer.params.ftol=1.0e-7, "mm.estimators=[{name: monte_carlo, params: {n_moves: 1000}}]"]   # the reference packings
  - label: "Monte Carlo 2e4 moves (its default)"
    set: [cs.minimizer.params.ftol=1.0e-7, "mm.estimators=[monte_carlo]"]   # the reference packings
compare: [cs.packings.phi_J, cs.packings.same_m, cs.z_mean, cs.P_m, cs.rattler_fraction, mm.mu_min.relative,
          fit.fit/delta_at_mu, z.z_predicted, cs.phi_mean]
figures: [front]
figure_dir: docs
