# expect: settings.1.minimizer.params.ftol; less than 1
name: to
kind: jamming_tradeoff
base: {n: 6, trials: 2}
settings:
  - {label: ref}
  - {minimizer: {name: fire, params: {ftol: 5}}}
