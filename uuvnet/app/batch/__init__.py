"""Monte Carlo batches: records (one JSON line per run), their summary, and the
executors that run seeds on a local pool or on dask. See ``docs/batch.md``."""

from uuvnet.app.batch.executors import LOCAL_DASK, run_batch
from uuvnet.app.batch.records import failure_record, read_records, run_one
from uuvnet.app.batch.summary import BatchSummary, Stats, summarise

__all__ = [
    "LOCAL_DASK",
    "BatchSummary",
    "Stats",
    "failure_record",
    "read_records",
    "run_batch",
    "run_one",
    "summarise",
]
