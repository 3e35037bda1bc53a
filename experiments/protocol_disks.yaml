# How the compression protocol moves the crossover friction mu* (issue 16),
# N = 30 Cundall-Strack disks (k_t/k_n = 2/7, FIRE for every relaxation):
# the quasi-static compress/decompress protocol of cs_n30.yaml, compression at
# four finite rates (dphi/dt = 1e-1, 1e-2, 1e-3, 1e-4 in sqrt(k_n/m), background
# damping gamma = 0.3; 1e-1 is 1e-2 in phi per time step, as fast as dt = 0.1
# allows) and one thermalised compression (rate 1e-3 in a Langevin
# bath at T = 1e-5 k_n s^2), all ending with the same quasi-static approach to
# 1e-16 < V/N < 2e-16 (docs/protocols.md). Ten friction coefficients of the
# cs_n30 grid (1e-4 to 10), 20 packings per mu and protocol: 1200 trials in all.
# Every ensemble has the same seed, so the six protocols start from the same
# random positions, trial for trial. The crossover stage measures mu* of each.
#   families run experiments/protocol_disks.yaml --executor serial
# Wall time on one core of this machine: docs/protocols.md.
name: protocol_disks
kind: pipeline
stages:
  - name: protocol_qs_n30
    kind: jamming_ensemble
    seed: 1616
    n: 30
    mu: &grid [0.0001, 0.000681, 0.00178, 0.00464, 0.0121, 0.0316, 0.0825, 0.215, 0.562, 10.0]
    trials: 20
    trials_per_unit: 20
    contact_law: &law
      name: cundall_strack
      params: {kt_ratio: 0.2857142857142857, damping: 0.0}
    minimizer: fire
    enumerator:
      name: jamming
      params: {phi_start: 0.6, dphi: 0.001}
  - name: protocol_rate_1e-1_n30
    kind: jamming_ensemble
    seed: 1616
    n: 30
    mu: *grid
    trials: 20
    trials_per_unit: 20
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.6, rate: 0.1, damping: 0.3}
  - name: protocol_rate_1e-2_n30
    kind: jamming_ensemble
    seed: 1616
    n: 30
    mu: *grid
    trials: 20
    trials_per_unit: 20
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.6, rate: 0.01, damping: 0.3}
  - name: protocol_rate_1e-3_n30
    kind: jamming_ensemble
    seed: 1616
    n: 30
    mu: *grid
    trials: 20
    trials_per_unit: 20
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.6, rate: 0.001, damping: 0.3}
  - name: protocol_rate_1e-4_n30
    kind: jamming_ensemble
    seed: 1616
    n: 30
    mu: *grid
    trials: 20
    trials_per_unit: 20
    contact_law: *law
    minimizer: fire
    enumerator:
      name: compression_rate
      params: {phi_start: 0.6, rate: 0.0001, damping: 0.3}
  - name: protocol_thermal_1e-3_n30
    kind: jamming_ensemble
    seed: 1616
    n: 30
    mu: *grid
    trials: 20
    trials_per_unit: 20
    contact_law: *law
    minimizer: fire
    enumerator:
      name: thermal_compression
      params: {phi_start: 0.6, rate: 0.001, damping: 0.3, temperature: 1.0e-5}
  - name: protocol_mu_star_n30
    kind: crossover
    seed: 16
    ensembles: [protocol_qs_n30, protocol_rate_1e-1_n30, protocol_rate_1e-2_n30, protocol_rate_1e-3_n30, protocol_rate_1e-4_n30,
                protocol_thermal_1e-3_n30]
    resamples: 1000
    figures: [z_mu]
    figure_dir: results
