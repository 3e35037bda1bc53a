# expect: stages; at least 1
name: pipe
kind: pipeline
stages: []
