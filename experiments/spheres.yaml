# Frictional spheres beyond the paper (issue 16): N = 32, 64 and 128
# bidisperse Cundall-Strack spheres (d: 3, diameters 1 and 1.4 50/50, equal
# masses, solid-sphere inertia, k_t/k_n = 2/7, cubic periodic cell, FIRE for
# every relaxation), ten friction coefficients of the cs_n30 grid (1e-4 to 10).
#
# * sph_qs_n32: 32 packings per mu, the small-N ensemble the power-series
#   model is fitted to (3D counting: N_c^0 = 3N' - 2, m_max = N' - 2);
# * sph_qs_n64, sph_rate_1e-{1,2,3}_n64: the quasi-static protocol and
#   compression at three finite rates (dphi/dt in sqrt(k_n/m), background
#   damping 0.3), 12 packings per mu, one seed (trial k of every protocol
#   starts from the same random positions);
# * sph_qs_n128: 4 packings per mu (at mu = 10 a packing takes ~1-2 CPU min).
#
# Every protocol ends with the same quasi-static approach to
# 1e-16 < V/N < 2e-16 (docs/protocols.md); compress_floor 1e-7 as the shipped
# disk ensembles. The crossover stage measures mu* of every ensemble at its N;
# the fits and predictions of the power-series model in 3D follow.
#   families run experiments/spheres.yaml --executor process --workers 2
# Wall time and results: docs/spheres.md.
name: spheres
kind: pipeline
stages:
  - name: sph_qs_n32
    kind: jamming_ensemble
    d: 3
    seed: 3200
    n: 32
    mu: &grid [0.0001, 0.000681, 0.00178, 0.00464, 0.0121, 0.0316, 0.0825, 0.215, 0.562, 10.0]
    trials: 32
    trials_per_unit: 8
    contact_law: &law
      name: cundall_strack
      params: {kt_ratio: 0.2857142857142857, damping: 0.0}
    minimizer: fire
    enumerator:
      name: jamming
      params: {phi_start: 0.45, dphi: 0.001, compress_floor: 1.0e-7}
  - name: sph_qs_n64
    kind: jamming_ensemble
    d: 3
    seed: 6400
    n: 64
    mu: *grid
    trials: 12
    trials_per_unit: 3
    contact_law: *law
    minimizer: fire
    enumerator:
      name: jamming
      params: {phi_start: 0.45, dphi: 0.001, compress_floor: 1.0e-7}
  - name: sph_rate_1e-1_n64
    kind: jamming_ensemble
    d: 3
    seed: 6400
    n: 64
    mu: *grid
    trials: 12
    trials_per_unit: 3
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.45, rate: 0.1, damping: 0.3, compress_floor: 1.0e-7}
  - name: sph_rate_1e-2_n64
    kind: jamming_ensemble
    d: 3
    seed: 6400
    n: 64
    mu: *grid
    trials: 12
    trials_per_unit: 3
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.45, rate: 0.01, damping: 0.3, compress_floor: 1.0e-7}
  - name: sph_rate_1e-3_n64
    kind: jamming_ensemble
    d: 3
    seed: 6400
    n: 64
    mu: *grid
    trials: 12
    trials_per_unit: 3
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.45, rate: 0.001, damping: 0.3, compress_floor: 1.0e-7}
  - name: sph_qs_n128
    kind: jamming_ensemble
    d: 3
    seed: 12800
    n: 128
    mu: *grid
    trials: 4
    trials_per_unit: 1
    contact_law: *law
    minimizer: fire
    enumerator:
      name: jamming
      params: {phi_start: 0.45, dphi: 0.001, compress_floor: 1.0e-7}
  - name: sph_mu_star
    kind: crossover
    seed: 64
    ensembles: [sph_qs_n32, sph_qs_n64, sph_rate_1e-1_n64, sph_rate_1e-2_n64, sph_rate_1e-3_n64, sph_qs_n128]
    resamples: 1000
    figures: [z_mu]
    figure_dir: results
  # The power-series model in 3D (N_c^0 = 3N' - 2, m_max = N' - 2 counted on
  # the N' non-rattlers; 3N - 2 and N - 2 on all N), fitted at N = 32 with
  # both c_m, and <z(mu)> predicted at N = 64 and 128 with no new fitted
  # parameter (N' from the N = 32 rattler fraction, and, as a check, the
  # target's measured N').
  - name: sph_fit_n32_unity
    kind: probability_fit
    ensemble: {experiment: sph_qs_n32, n: 32}
    model: {name: power_series, params: {c_m: unity, counting: all}}
  - name: sph_fit_n32_exponential
    kind: probability_fit
    ensemble: {experiment: sph_qs_n32, n: 32}
    model: {name: power_series, params: {c_m: exponential, counting: all}}
  - name: sph_fit_n32_unity_backbone
    kind: probability_fit
    ensemble: {experiment: sph_qs_n32, n: 32}
    model: {name: power_series, params: {c_m: unity, counting: backbone}}
  - name: sph_fit_n32_exponential_backbone
    kind: probability_fit
    ensemble: {experiment: sph_qs_n32, n: 32}
    model: {name: power_series, params: {c_m: exponential, counting: backbone}}
  - name: sph_z_prediction
    kind: z_prediction
    fits: [sph_fit_n32_exponential_backbone, sph_fit_n32_unity_backbone, sph_fit_n32_exponential, sph_fit_n32_unity]
    ensembles:
      - {experiment: sph_qs_n32, n: 32}
      - {experiment: sph_qs_n64, n: 64}
      - {experiment: sph_qs_n128, n: 128}
    z_measure: backbone
    backbone_inputs: [rattler_fraction, measured]
    figures: [fig4b, fig4c, fit_diagnostics, fit_rows]
    figure_dir: results
