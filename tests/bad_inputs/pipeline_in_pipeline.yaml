# expect: stages.0.kind; cannot hold another pipeline
name: pipe
kind: pipeline
stages:
  - {name: inner, kind: pipeline, stages: []}
