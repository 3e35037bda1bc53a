# expect: stages.1.name; 'a' names two stages
name: pipe
kind: pipeline
stages:
  - {name: a, kind: jamming_ensemble, n: 6, trials: 2}
  - {name: a, kind: jamming_ensemble, n: 8, trials: 2}
