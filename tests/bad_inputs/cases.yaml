# Bad command lines (tests/test_bad_inputs.py); every other *.yaml here is a bad
# experiment file whose first line says what its refusal must contain.
#
# Each case: argv (after `families`), the fragments stderr must contain, and the
# database it runs against: `missing` (a path that does not exist: it must not be
# created), `existing` (a copy of a small stored database), `empty` (a zero-byte
# file) or `garbage` (a text file): these three must not change.
# Placeholders: {db} the database URL, {tmp} a temporary folder, {inputs} this
# folder, {good} a valid experiment file (valid/small.yaml).
# xfail: a known gap, with the owner who closes it.

- id: workers_zero
  argv: [run, "{good}", --workers, "0", --executor, process]
  expect: ["--workers", ">= 1", "got 0"]
  db: missing
- id: workers_negative
  argv: [run, "{good}", --workers, "-3"]
  expect: ["--workers", ">= 1", "got -3"]
  db: missing
- id: workers_not_a_number
  argv: [run, "{good}", --workers, two]
  expect: ["--workers", "invalid int value", "'two'"]
  db: missing
- id: unknown_executor
  argv: [run, "{good}", --executor, threads]
  expect: ["--executor", "invalid choice", "'threads'", "serial"]
  db: missing
- id: scheduler_without_dask
  argv: [run, "{good}", --scheduler, "tcp://127.0.0.1:8786"]
  expect: ["--scheduler", "--executor dask"]
  db: missing
- id: missing_experiment_file
  argv: [run, "{tmp}/no_such_file.yaml"]
  expect: ["no_such_file.yaml", "cannot read the file"]
  db: missing
- id: experiment_file_is_a_folder
  argv: [run, "{inputs}/valid"]
  expect: ["valid", "cannot read the file"]
  db: missing
- id: database_url_invalid
  argv: [run, "{good}"]
  db_url: "notadialect://what"
  expect: ["cannot open database", "notadialect://what"]
  db: missing
- id: database_folder_missing
  argv: [run, "{good}"]
  db_url: "sqlite:///{tmp}/no/such/folder/x.db"
  expect: ["database", "does not exist"]
  db: missing
- id: set_bad_value
  argv: [run, "{good}", --set, "trials=abc"]
  expect: ["--set trials=abc", "trials", "expected an integer", "'abc'"]
  db: missing
- id: set_bool_value
  argv: [run, "{good}", --set, "trials=yes"]
  expect: ["--set trials=yes", "trials", "expected an integer", "True"]
  db: missing
- id: set_unknown_key
  argv: [run, "{good}", --set, "trails=3"]
  expect: ["--set trails=3", "trails", "unknown key"]
  db: missing
- id: set_without_equals
  argv: [run, "{good}", --set, "trials"]
  expect: ["--set trials", "KEY=VALUE"]
  db: missing
- id: set_into_a_number
  argv: [run, "{good}", --set, "trials.x=1"]
  expect: ["--set trials.x=1", "trials is 4", "not a mapping"]
  db: missing
- id: set_index_out_of_range
  argv: [run, "{inputs}/valid/pipeline.yaml", --set, "stages.5.trials=3"]
  expect: ["--set stages.5.trials=3", "stages is a list of 2", "not an index 0..1"]
  db: missing
- id: set_index_into_a_mapping
  argv: [run, "{good}", --set, "n.x=8"]
  expect: ["--set n.x=8", "n is 6", "not a mapping"]
  db: missing
- id: set_bad_yaml
  argv: [run, "{good}", --set, "n=[6, 8"]
  expect: ["--set n=[6, 8", "not YAML"]
  db: missing
- id: set_empty_part
  argv: [run, "{good}", --set, "minimizer..dt0=1"]
  expect: ["--set minimizer..dt0=1", "empty part"]
  db: missing
- id: set_plugin_param_out_of_bounds
  argv: [run, "{good}", --set, "enumerator.params.dphi=2"]
  expect: ["--set enumerator.params.dphi=2", "enumerator.params.dphi", "less than or equal to 0.1"]
  db: missing
- id: query_missing_database
  argv: [query, summary, -e, quickstart]
  expect: ["no such file", "families run creates it"]
  db: missing
- id: query_database_without_tables
  argv: [query, summary, -e, quickstart]
  expect: ["holds no frictional-families tables"]
  db: empty
- id: query_file_that_is_not_a_database
  argv: [query, summary, -e, quickstart]
  expect: ["cannot open database", "not a database"]
  db: garbage
- id: plot_on_a_database_without_tables
  argv: [plot, q2_phi, pj]
  expect: ["holds no frictional-families tables"]
  db: empty
- id: query_named_without_experiment
  argv: [query, summary]
  expect: ["query 'summary' needs --experiment NAME"]
  db: existing
- id: query_unknown_named
  argv: [query, summery, -e, pj]
  expect: ["unknown query 'summery'", "summary", "packings", "--sql"]
  db: existing
- id: query_nothing
  argv: [query]
  expect: ["name a query or pass --sql", "summary"]
  db: existing
- id: query_name_and_sql
  argv: [query, summary, --sql, "SELECT 1"]
  expect: ["not both"]
  db: existing
- id: query_unknown_experiment
  argv: [query, summary, -e, quickstrat]
  expect: ["no stored experiment named 'quickstrat'", "stored: pipe, pj, ps"]
  db: existing
- id: query_table_unknown_experiment
  argv: [query, table, -e, nope]
  expect: ["no stored experiment named 'nope'", "stored: pipe, pj, ps"]
  db: existing
- id: query_unknown_format
  argv: [query, summary, -e, pj, --format, xml]
  expect: ["--format", "invalid choice", "'xml'", "json"]
  db: existing
- id: sql_drop_table
  argv: [query, --sql, "DROP TABLE packings"]
  expect: ["read-only", "DROP TABLE packings"]
  db: existing
- id: sql_delete
  argv: [query, --sql, "DELETE FROM experiments"]
  expect: ["read-only", "DELETE FROM experiments"]
  db: existing
- id: sql_update
  argv: [query, --sql, "UPDATE experiments SET name = 'x'"]
  expect: ["read-only", "UPDATE experiments"]
  db: existing
- id: sql_insert
  argv: [query, --sql, "INSERT INTO experiments (name) VALUES ('x')"]
  expect: ["read-only", "INSERT INTO experiments"]
  db: existing
- id: sql_create_table
  argv: [query, --sql, "CREATE TABLE t (x INTEGER)"]
  expect: ["read-only", "CREATE TABLE"]
  db: existing
- id: sql_attach
  argv: [query, --sql, "ATTACH DATABASE '{tmp}/attached.db' AS other"]
  expect: ["read-only", "ATTACH DATABASE"]
  db: existing
  not_created: "{tmp}/attached.db"
- id: sql_pragma_write
  argv: [query, --sql, "PRAGMA user_version = 7"]
  expect: ["read-only"]
  db: existing
- id: sql_syntax_error
  argv: [query, --sql, "SELEC * FROM packings"]
  expect: ["query failed", "syntax error"]
  db: existing
- id: sql_unknown_table
  argv: [query, --sql, "SELECT * FROM nowhere"]
  expect: ["query failed", "no such table: nowhere"]
  db: existing
- id: compare_pipeline_ambiguous
  argv: [compare, pipe, pipe]
  expect: ["'pipe' is a pipeline", "2 of its stages share observables with 'pipe'", "name one stage: pj, ps"]
  db: existing
- id: compare_nothing_in_common
  argv: [compare, pipe, ps, --observable, N_s]
  expect: ["'pipe' is a pipeline", "none of its stages share observables with 'ps'"]
  db: existing
- id: compare_unknown_experiment
  argv: [compare, pj, nope]
  expect: ["no stored experiment named 'nope'", "stored: pipe, pj, ps"]
  db: existing
- id: compare_missing_database
  argv: [compare, a, b]
  expect: ["no such file"]
  db: missing
- id: plot_unknown_figure
  argv: [plot, fig9, pj]
  expect: ["no figure 'fig9'", "q2_phi"]
  db: existing
- id: plot_pipeline_no_stage_draws_it
  argv: [plot, fig9, pipe]
  expect: ["'pipe' is a pipeline", "none of its stages draw figure 'fig9'", "pj, ps"]
  db: existing
- id: plot_unknown_experiment
  argv: [plot, q2_phi, nope]
  expect: ["no stored experiment named 'nope'"]
  db: existing
- id: plot_missing_database
  argv: [plot, q2_phi, small]
  expect: ["no such file"]
  db: missing
- id: plot_output_folder_missing
  argv: [plot, q2_phi, pj, -o, "{tmp}/no/such/folder/f.png"]
  expect: ["-o", "does not exist"]
  db: existing
- id: experiments_missing_database
  argv: [experiments]
  expect: ["no such file"]
  db: missing
- id: export_missing_database
  argv: [export, small, --packing, "1"]
  expect: ["no such file"]
  db: missing
- id: export_unknown_experiment
  argv: [export, nope, --packing, "1"]
  expect: ["nope"]
  db: existing
- id: export_output_folder_missing
  argv: [export, pj, --packing, "1", -o, "{tmp}/no/such/folder/p.json"]
  expect: ["does not exist"]
  db: existing
- id: export_needs_packing_or_family
  argv: [export, pj]
  expect: ["one of the arguments --packing --family"]
  db: existing
- id: no_subcommand
  argv: []
  expect: ["required", "command"]
  db: missing
- id: unknown_subcommand
  argv: [runn, "{good}"]
  expect: ["invalid choice", "'runn'"]
  db: missing
