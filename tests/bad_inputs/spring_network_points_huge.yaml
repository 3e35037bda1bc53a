# expect: mu_grid.points; less than or equal to 10000
name: sn
kind: spring_network
parents: {experiment: x}
mu_grid: {points: 100000000}
