"""``acrobat sweep``: Monte Carlo and grid studies of the co-simulation (or of the closed form) on Dask.

One module per concept: :mod:`.spec` (the sweep file and its schema), :mod:`.runs` (run id ->
values -> problem), :mod:`.work` (a chunk of runs on a worker), :mod:`.engine` (the Dask
cluster and the chunks as tasks), :mod:`.store` (Parquet parts, the merge, resume),
:mod:`.summary` (summary.json), :mod:`.plots` (--plot), :mod:`.cli` (the subcommand). docs/sweeps.md
describes the format, the engine and its guarantees.
"""
