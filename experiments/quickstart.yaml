# Quick start: the whole pipeline in about a minute on 2 cores.
#  1. frictionless jamming of N = 6 bidisperse disks: every distinct
#     mechanically stable packing (the paper counts N_s = 20) and Fig. 1a;
#  2. Cundall-Strack packings at N = 12 and N = 24 over five friction values;
#  3. mu_min of 20 of the N = 24 packings, exact (lp, socp) and by the paper's
#     Monte Carlo, with seconds against error (every lp mu_min <= the mu made at);
#  4. the power-series model of P_m(mu) (c_m exponential) fitted at N = 12 in
#     both countings (on the N' non-rattlers, and on all N as the paper
#     writes it), and <z(mu)> predicted for N = 24 with no new fitted
#     parameter (a reduced Fig. 4); the residuals are printed.  The N'
#     counting takes the rattler fraction r(mu) measured at N = 12 as an
#     input (N' ~ Binomial(24, 1 - r)).
# Everything lands in the database (families.db by default); figures in results/.
name: quickstart
kind: pipeline
stages:
  - name: quickstart_n6
    kind: jamming_ensemble
    seed: 1
    n: 6
    mu: 0
    trials: 400
    trials_per_unit: 50
    contact_law: frictionless
    minimizer: fire
    enumerator: {name: jamming, params: {phi_start: 0.6, dphi: 0.001}}
    figures: [q2_phi]
  - name: quickstart_cs
    kind: jamming_ensemble
    seed: 2
    n: [12, 24]
    mu: [0.001, 0.01, 0.1, 1.0, 10.0]
    trials: 40
    trials_per_unit: 20
    contact_law: cundall_strack
    minimizer: fire
    figures: [z_mu, P_m]
  - name: quickstart_mu_min
    kind: stability
    packings: {experiment: quickstart_cs, n: 24, mu: [0.01, 0.1], limit: 10}
    estimators:
      - lp
      - socp
      - {name: monte_carlo, params: {n_moves: 2000, restarts: 2}}
    reference: 0
    packings_per_unit: 10
    figures: [tradeoff]
  - name: quickstart_fit_n12
    kind: probability_fit
    ensemble: {experiment: quickstart_cs, n: 12}
    model: {name: power_series, params: {c_m: exponential, counting: backbone}}
  - name: quickstart_fit_n12_all
    kind: probability_fit
    ensemble: {experiment: quickstart_cs, n: 12}
    model: {name: power_series, params: {c_m: exponential, counting: all}}
  - name: quickstart_z
    kind: z_prediction
    fits: [quickstart_fit_n12, quickstart_fit_n12_all]
    ensembles: [{experiment: quickstart_cs, n: 12}, {experiment: quickstart_cs, n: 24}]
    backbone_inputs: [rattler_fraction]
    figures: [fig4b, fig4c, fit_diagnostics, fit_rows]
