"""``calibtool batch``: many logs of a fleet solved on a process pool or a Dask cluster, and the
fleet's drift report (docs/batch.md).

- ``manifest``: the jobs (CSV, YAML, a directory or glob of logs), strict one-line errors;
- ``job``: one job as a worker runs it (the solve of ``calibtool solve``, an atomic run directory,
  the input key a rerun recognizes it by);
- ``backends``: local process pool, Dask LocalCluster, Dask scheduler (Dask imported lazily);
- ``run``: the use case (skip finished jobs, dispatch, batch.json, the fleet's files);
- ``drift``: per robot, the parameters' histories and the flags (pure);
- ``fleet``: results to drift records, fleet.csv, fleet.json, the Gauge R&R study file;
- ``html``: fleet.html.
"""
