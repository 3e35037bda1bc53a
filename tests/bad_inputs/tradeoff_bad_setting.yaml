# expect: settings.1.minimizer.params.ftol; less than 1
name: to
kind: tradeoff
base: {name: b, kind: jamming_ensemble, n: 6, trials: 2}
settings:
  - {label: ref}
  - {label: bad, set: [minimizer.params.ftol=5]}
