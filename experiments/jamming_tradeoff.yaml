# Speed against accuracy of frictionless jamming at N = 30: the same 20
# initial states under looser FIRE tolerances, a wider V/N window and coarser
# compression steps. The first setting is the reference.
name: jamming_tradeoff
kind: jamming_tradeoff
seed: 11
base:
  n: 30
  trials: 20
  trials_per_unit: 10
settings:
  - label: "reference: ftol 1e-7"
    minimizer: {name: fire, params: {ftol: 1.0e-7}}
  - label: "default: ftol 1e-5"
    minimizer: {name: fire, params: {ftol: 1.0e-5}}
  - label: "ftol 1e-3"
    minimizer: {name: fire, params: {ftol: 1.0e-3}}
  - label: "window 1e-12..2e-12"
    enumerator: {name: jamming, params: {v_low: 1.0e-12, v_high: 2.0e-12}}
  - label: "window 1e-8..2e-8"
    enumerator: {name: jamming, params: {v_low: 1.0e-8, v_high: 2.0e-8}}
  - label: "dphi 1e-2"
    enumerator: {name: jamming, params: {dphi: 1.0e-2}}
figures: [tradeoff]
