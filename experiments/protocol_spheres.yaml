# How the compression protocol moves the crossover friction mu* for spheres
# (issue 16): N = 32 bidisperse Cundall-Strack spheres (diameters 1 and 1.4,
# k_t/k_n = 2/7, solid-sphere inertia, cubic periodic cell, FIRE for every
# relaxation), under the quasi-static compress/decompress protocol, compression
# at a finite rate (dphi/dt = 1e-2, background damping 0.3) and a thermalised
# compression (rate 1e-3, T = 1e-5 k_n s^2), all ending with the same
# quasi-static approach to 1e-16 < V/N < 2e-16 (docs/protocols.md). Seven
# friction coefficients from 1e-4 to 10, 8 packings per mu and protocol (168
# trials: a first look, sized for one core in minutes), phi_start 0.45 (below
# random loose packing of frictional spheres), one seed for all three
# ensembles. The crossover stage measures mu*.
#   families run experiments/protocol_spheres.yaml --executor process --workers 2
# Wall time on this machine: docs/protocols.md.
name: protocol_spheres
kind: pipeline
stages:
  - name: protocol_sph_qs_n32
    kind: jamming_ensemble
    d: 3
    seed: 3232
    n: 32
    mu: &grid [0.0001, 0.00178, 0.0121, 0.0825, 0.215, 0.562, 10.0]
    trials: 8
    trials_per_unit: 4
    contact_law: &law
      name: cundall_strack
      params: {kt_ratio: 0.2857142857142857, damping: 0.0}
    minimizer: fire
    enumerator:
      name: jamming
      params: {phi_start: 0.45, dphi: 0.001}
  - name: protocol_sph_rate_1e-2_n32
    kind: jamming_ensemble
    d: 3
    seed: 3232
    n: 32
    mu: *grid
    trials: 8
    trials_per_unit: 4
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.45, rate: 0.01, damping: 0.3}
  - name: protocol_sph_thermal_1e-3_n32
    kind: jamming_ensemble
    d: 3
    seed: 3232
    n: 32
    mu: *grid
    trials: 8
    trials_per_unit: 4
    contact_law: *law
    minimizer: fire
    enumerator:
      name: thermal_compression
      params: {phi_start: 0.45, rate: 0.001, damping: 0.3, temperature: 1.0e-5}
  - name: protocol_sph_mu_star_n32
    kind: crossover
    seed: 32
    ensembles: [protocol_sph_qs_n32, protocol_sph_rate_1e-2_n32, protocol_sph_thermal_1e-3_n32]
    resamples: 1000
    figures: [z_mu]
    figure_dir: results
