# expect: stages.0.kind; an inline stage cannot be a pipeline
name: pipe
kind: pipeline
stages:
  - {name: inner, kind: pipeline, stages: []}
