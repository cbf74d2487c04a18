"""Re-analysis of stored tests with the current method (``ema reanalyze``).

- `backend.reanalysis.engine`: which tests are behind, the batch task (read raw signals from the
  database in one query, analyse, write the results in one statement), and the runners: in this
  process, a process pool (the default) or a Dask distributed cluster (``--scheduler``);
- `backend.reanalysis.confirm`: the confirmation, which puts the new results in force per
  actuator (the old ones kept) and recomputes baselines, detector state, status and alarms
  without notifying webhooks of history.
"""
