"""Campaigns: a TOML file of sweeps, run in parallel into a Parquet dataset.

- :mod:`spec` — parse, validate and expand a campaign file (nothing is evaluated as code)
- :mod:`identity` — run ids and provenance checksums
- :mod:`task` — what an executor takes and gives (Task, RunOutcome, the Executor protocol), one run inside a worker
- :mod:`executor`, :mod:`dask_executor` — the two executors: the supervised local process pool, and Dask
- :mod:`store` — the output folder: journal, time series, runs.parquet, manifest
- :mod:`runner` — plan, run, resume, status
- :mod:`report` — summaries and figures of a finished campaign
"""

from .runner import plan, read_runs, run, status
from .spec import Campaign, CampaignError, load, parse

__all__ = ["Campaign", "CampaignError", "load", "parse", "plan", "read_runs", "run", "status"]
