# Speed against accuracy of frictionless jamming at N = 30: the same 20
# initial states under looser FIRE tolerances, a wider V/N window and coarser
# compression steps (kind `tradeoff`: settings are `--set` overrides of the
# base; the first is the reference). Partner packings (same initial state) are
# compared one by one: |phi_J - phi_J,ref|, N_c, m, the same packing or not.
name: jamming_tradeoff
kind: tradeoff
base:
  name: n30
  kind: jamming_ensemble
  seed: 11
  n: 30
  trials: 20
  trials_per_unit: 10
settings:
  - label: "reference: ftol 1e-7"
    set: [minimizer.params.ftol=1.0e-7]
  - label: "default: ftol 1e-5"
    default: true
  - label: "ftol 1e-3"
    set: [minimizer.params.ftol=1.0e-3]
  - label: "window 1e-12..2e-12"
    set: [enumerator.params.v_low=1.0e-12, enumerator.params.v_high=2.0e-12]
  - label: "window 1e-8..2e-8"
    set: [enumerator.params.v_low=1.0e-8, enumerator.params.v_high=2.0e-8]
  - label: "dphi 1e-2"
    set: [enumerator.params.dphi=1.0e-2]
  - label: "damped MD (dt 0.1, gamma 0.3)"
    set: [minimizer=damped_md]
  - label: "20 trials -> 10"
    set: [trials=10]
compare: [n30.packings.phi_J, n30.packings.same_packing, n30.packings.same_m, n30.phi_mean, n30.z_mean]
figures: [front]
figure_dir: docs
