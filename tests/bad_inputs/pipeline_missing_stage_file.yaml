# expect: stages.0; cannot read the file; no_such_stage.yaml
name: pipe
kind: pipeline
stages: [no_such_stage.yaml]
