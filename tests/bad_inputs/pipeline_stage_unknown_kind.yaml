# expect: stages.0.kind; 'ensemble'; jamming_ensemble
name: pipe
kind: pipeline
stages:
  - {name: a, kind: ensemble, n: 6, trials: 2}
