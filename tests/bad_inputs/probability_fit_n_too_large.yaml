# expect: ensemble.n; less than or equal to 4096
name: fit
kind: probability_fit
ensemble: {experiment: x, n: 100000}
model: power_series
