# expect: 'nowhere'; not in the database
name: fit
kind: probability_fit
ensemble: {experiment: nowhere, n: 12}
model: {name: power_series, params: {c_m: exponential}}
