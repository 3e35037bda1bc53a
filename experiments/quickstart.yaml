# Quick start: the whole pipeline in about a minute on 2 cores.
# Frictionless jamming of N = 6 bidisperse disks: every distinct mechanically
# stable packing (the paper counts N_s = 20), stored in SQLite, and Fig. 1a.
name: quickstart
kind: jamming_ensemble
seed: 1
n: 6
mu: 0
trials: 400
trials_per_unit: 50
contact_law: frictionless
minimizer: fire
enumerator:
  name: jamming
  params: {phi_start: 0.6, dphi: 0.001}
figures: [q2_phi]
