# expect: packings.limit; expected an integer; True
name: stab
kind: stability
packings: {experiment: x, limit: true}
estimators: [lp]
