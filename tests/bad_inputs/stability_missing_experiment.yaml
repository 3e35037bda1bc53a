# expect: packings.experiment; 'nowhere'; run it first
name: stab
kind: stability
packings: {experiment: nowhere}
estimators: [lp]
