"""Monte Carlo campaigns over uncertain vehicles, noise and steps (issue 12): the spec's
`monte_carlo:` block (spec), the draws of each run (draws), its metrics (metrics), the engines
(engine: local processes or dask.distributed, resumable, Parquet) and the tables (report).
ROS-free; docs/robustness.md."""
