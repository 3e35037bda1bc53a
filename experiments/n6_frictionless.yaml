# All distinct mechanically stable packings of N = 6 frictionless bidisperse
# disks (the paper, after Gao et al. 2006, counts N_s = 20), and Fig. 1a at mu = 0.
name: n6_frictionless
kind: jamming_ensemble
seed: 2026
n: 6
mu: 0
trials: 5000
trials_per_unit: 250
contact_law: frictionless
minimizer:
  name: fire
  params: {ftol: 1.0e-5}
enumerator:
  name: jamming
  params: {phi_start: 0.6, dphi: 1.0e-3, v_low: 1.0e-16, v_high: 2.0e-16}
grouping: {phi_tol: 1.0e-6, spectrum_tol: 1.0e-5}
figures: [q2_phi]
