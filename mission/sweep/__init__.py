"""Monte-Carlo sweeps of in-process missions on Dask (``cpf sweep``).

- ``spec``: the sweep file (scenario, vary, sample, seeds), validated against the scenario
  schema, its points and per-run seeds (numpy SeedSequence);
- ``runner``: what a worker does with a chunk of runs (one row each);
- ``engine``: the chunks on a Dask cluster (embedded LocalCluster or ``--scheduler``), rows
  written as chunks finish, a rerun skipping what is there;
- ``dataset``: ``DIR/runs.parquet``, a parquet dataset of one part per chunk;
- ``report``: ``DIR/summary.png`` and ``DIR/summary.md`` from the dataset alone;
- ``parent_watch``: the embedded workers end with the process that started them.
"""

from mission.sweep.spec import SweepSpec, load_sweep

__all__ = ["SweepSpec", "load_sweep"]
