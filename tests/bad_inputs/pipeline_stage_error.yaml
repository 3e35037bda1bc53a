# expect: stages.1.trials; expected an integer; True
name: pipe
kind: pipeline
stages:
  - {name: a, kind: jamming_ensemble, n: 6, trials: 2}
  - {name: b, kind: jamming_ensemble, n: 6, trials: true}
