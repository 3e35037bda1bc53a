# expect: fits; 'nofit'
name: z
kind: z_prediction
fits: [nofit]
ensembles: [{experiment: x, n: 12}]
