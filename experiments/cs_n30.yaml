# Frictional packings at jamming onset, N = 30 (symbols of Fig. 4b/4c of the paper):
# Cundall-Strack disks (k_t/k_n = 2/7), FIRE with rotations, compress/decompress
# to 1e-16 < V/N < 2e-16 (V includes the tangential springs), 1000 packings per mu
# on 13 log-spaced friction coefficients from 1e-4 to 10.
# Run time on 2 cores (process executor, 2 workers): see docs/friction.md.
name: cs_n30
kind: jamming_ensemble
seed: 3030
n: 30
mu: [0.0001, 0.000261, 0.000681, 0.00178, 0.00464, 0.0121, 0.0316, 0.0825, 0.215, 0.562, 1.47, 3.83, 10.0]
trials: 1000
trials_per_unit: 50
contact_law:
  name: cundall_strack
  params: {kt_ratio: 0.2857142857142857, damping: 0.0}
minimizer: fire
enumerator:
  name: jamming
  # compress_floor: relaxations before the first decompression stop at V/N < 1e-7 (issue 15;
  # the old and new protocols compared in docs/performance.md)
  # regrow_factor: after 8 relaxations in one direction the step grows back by 2.5, not 2, so
  # that a creeping state cannot cycle on the dyadic lattice of steps dphi 2^-k (issue 15;
  # docs/performance.md, 'The regrowth lattice')
  params: {phi_start: 0.6, dphi: 0.001, compress_floor: 1.0e-7, regrow_factor: 2.5}
store_contact_forces: true
