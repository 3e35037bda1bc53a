# expect: estimators.1; unknown stability plugin 'exact'; lp
name: stab
kind: stability
packings: {experiment: x}
estimators: [lp, exact]
