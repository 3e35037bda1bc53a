# a valid pipeline, for the --set cases in cases.yaml
name: pipe
kind: pipeline
stages:
  - {name: pa, kind: jamming_ensemble, n: 6, trials: 2}
  - {name: pb, kind: jamming_ensemble, n: 8, trials: 2}
