# Speed against accuracy of the spring-network volumes V_m(mu) (Figs. 2c, 3)
# on two N = 6 parents (families 0 and 1), one knob at a time: the m = 1
# arclength step ds, the m = 2 grid dlambda, the fan rays at the zeros of
# mu_min, the m = 1 event refinement. The first setting is the reference (every
# knob finer than the default); V_m(mu) is compared at each mu of the grid,
# relatively. Results: docs/tradeoffs.md.
#   families run experiments/tradeoff_spring_network.yaml --executor process --workers 2
name: tradeoff_spring_network
kind: tradeoff
base:
  name: chain
  kind: pipeline
  stages:
    - name: n6
      kind: jamming_ensemble
      seed: 2026
      n: 6
      mu: 0
      trials: 400
      trials_per_unit: 100
      contact_law: frictionless
      minimizer: {name: fire, params: {ftol: 1.0e-5}}
      enumerator: {name: jamming, params: {phi_start: 0.6, dphi: 1.0e-3, v_low: 1.0e-16, v_high: 2.0e-16}}
    - name: sn
      kind: spring_network
      seed: 0
      parents: {experiment: n6, m: 0, one_per_family: true, families: [0, 1]}
      orders: [1, 2]
      enumerator:
        name: spring_network
        params: {solver: direct, ds: 5.0e-3, dlambda: 4.0e-2, tension: either, events: true, event_refine: 8,
                 fans: true, fan_rays: 32, fan_rings: 6, metric_box: true}
      stability: lp
      mu_grid: {low: 1.0e-4, high: 10.0, points: 26}
      measures: [configuration]
      slope_fit: [{mu_low: 1.0e-4, mu_high: 1.0e-2}]
      prefactor_mu: 1.0e-3
settings:
  - label: "reference: ds 2.5e-3, dlambda 2e-2, 64 rays"
    set: [sn.enumerator.params.ds=2.5e-3, sn.enumerator.params.dlambda=2.0e-2, sn.enumerator.params.fan_rays=64]
  - label: "default: ds 5e-3, dlambda 4e-2, 32 rays"
    default: true
  - label: "ds 1e-2"
    set: [sn.enumerator.params.ds=1.0e-2]
  - label: "dlambda 8e-2"
    set: [sn.enumerator.params.dlambda=8.0e-2]
  - label: "16 rays"
    set: [sn.enumerator.params.fan_rays=16]
  - label: "no fans"
    set: [sn.enumerator.params.fans=false]
  - label: "event refinement 2"
    set: [sn.enumerator.params.event_refine=2]
compare: [sn.V_m.configuration, sn.volume_prefactor, sn.volume_slope, sn.volume_total, sn.branches]
figures: [front]
figure_dir: docs
