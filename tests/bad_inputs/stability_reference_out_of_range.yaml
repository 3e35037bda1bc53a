# expect: reference; index 2; 0 to 0
name: stab
kind: stability
packings: {experiment: x}
estimators: [lp]
reference: 2
