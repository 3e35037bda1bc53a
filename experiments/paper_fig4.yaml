# The whole Fig. 4 chain of the paper: the Cundall-Strack ensembles at
# N = 30, 64 and 128 (each resumes if already stored), the power-series
# model with c_m = 1 and delta = 1 (Fig. 4a), maximum-likelihood fits of both
# c_m models at N = 30 (Fig. 4b), and <z(mu)> predicted for N = 64 and 128
# from the N = 30 fits with no new fitted parameter (Fig. 4c).
#
# Every model is fitted in both countings of the saddle order: on all N
# disks (N_c^0 = 2N - 1, m_max = N/2 - 1: the paper as written) and on each
# packing's N' non-rattlers (N_c^0 = 2N' - 1, m_max = floor((N' - 1)/2):
# where the measured m lives).  A prediction with the N' counting needs the
# distribution of N' at the target N: the rattler fraction r(mu) measured at
# N = 30 (N' ~ Binomial(N, 1 - r)), an input measured at small N, and, as a
# check, the target ensemble's own N'.  docs/probability.md has the numbers.
name: paper_fig4
kind: pipeline
stages:
  - cs_n30.yaml
  - cs_n64.yaml
  - cs_n128.yaml
  - name: fig4a_unity_delta1
    kind: probability_fit
    ensemble: {experiment: cs_n30, n: 30}
    model: {name: power_series, params: {c_m: unity, counting: all, delta: 1.0, fit_params: []}}
    figures: [fig4a]
  - name: fig4a_unity_delta1_backbone
    kind: probability_fit
    ensemble: {experiment: cs_n30, n: 30}
    model: {name: power_series, params: {c_m: unity, counting: backbone, delta: 1.0, fit_params: []}}
    figures: [fig4a]
  - name: fit_n30_unity
    kind: probability_fit
    ensemble: {experiment: cs_n30, n: 30}
    model: {name: power_series, params: {c_m: unity, counting: all}}
  - name: fit_n30_exponential
    kind: probability_fit
    ensemble: {experiment: cs_n30, n: 30}
    model: {name: power_series, params: {c_m: exponential, counting: all}}
  - name: fit_n30_unity_backbone
    kind: probability_fit
    ensemble: {experiment: cs_n30, n: 30}
    model: {name: power_series, params: {c_m: unity, counting: backbone}}
  - name: fit_n30_exponential_backbone
    kind: probability_fit
    ensemble: {experiment: cs_n30, n: 30}
    model: {name: power_series, params: {c_m: exponential, counting: backbone}}
  - name: fig4_z_prediction
    kind: z_prediction
    fits: [fit_n30_exponential_backbone, fit_n30_unity_backbone, fit_n30_exponential, fit_n30_unity]
    ensembles:
      - {experiment: cs_n30, n: 30}
      - {experiment: cs_n64, n: 64}
      - {experiment: cs_n128, n: 128}
    z_measure: backbone        # <z> = 2 N_c / N' over non-rattlers, as the paper plots it
    backbone_inputs: [rattler_fraction, measured]
    figures: [fig4b, fig4c, fit_diagnostics, fit_rows]
  - name: fig4_z_prediction_from_m
    kind: z_prediction
    fits: [fit_n30_exponential, fit_n30_unity]
    ensembles:
      - {experiment: cs_n30, n: 30}
      - {experiment: cs_n64, n: 64}
      - {experiment: cs_n128, n: 128}
    z_measure: from_m          # 2 (2N - 1 - <m>) / N: the paper's formula on the measured m
    figures: [fig4c]
