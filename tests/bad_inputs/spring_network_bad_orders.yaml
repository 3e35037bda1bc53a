# expect: orders; 1 and 2; 3
name: sn
kind: spring_network
parents: {experiment: x}
orders: [3]
