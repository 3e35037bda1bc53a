# expect: estimators; at least 1
name: stab
kind: stability
packings: {experiment: x}
estimators: []
