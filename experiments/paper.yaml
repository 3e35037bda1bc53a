# The whole paper in one command (issue 15):
#   families run experiments/paper.yaml --executor process --workers 2
# in order: Fig. 1a and the N = 6 count (n6_frictionless), Figs. 1b, 2c and 3
# (n6_spring_network: m = 1 and m = 2 branches of every m = 0 family, V_m(mu)),
# the Cundall-Strack ensembles at N = 30, 64 and 128 with the fits and the
# predictions of Fig. 4 (paper_fig4.yaml, included stage by stage), and the
# exact mu_min of the N = 30 packings against the paper's Monte Carlo, and
# the crossover mu* of the three disk ensembles (beyond the paper).
# Every stage is resumable on its own and stored under its own name, so a
# second run only finishes what is missing. Wall time per stage on this
# machine: docs/performance.md, 'The paper pipeline'.
name: paper
kind: pipeline
stages:
  - n6_frictionless.yaml
  - n6_spring_network.yaml
  - paper_fig4.yaml
  - name: mu_min_n30
    kind: stability
    packings: {experiment: cs_n30, limit: 40}
    estimators:
      - lp
      - monte_carlo
    reference: 0
    packings_per_unit: 20
    figures: [tradeoff]
    figure_dir: results
  # Beyond the paper (issue 16): the crossover friction mu* of the three
  # Cundall-Strack disk ensembles (where <z(mu)> is halfway between its
  # limits, bootstrap error), to set beside the paper's mu* ~ 1e-2 for disks.
  - name: disk_mu_star
    kind: crossover
    seed: 30
    ensembles: [cs_n30, cs_n64, cs_n128]
    resamples: 1000
    figures: [z_mu]
    figure_dir: results
