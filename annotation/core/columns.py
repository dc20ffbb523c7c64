"""Many rows of a PostgreSQL query as numpy columns, in one round trip and without a Python object per value.

The query aggregates each column with string_agg over the values' binary send functions
(``int8send``, ``int4send``, ``int2send``, ``boolsend``, ``float8send``, ``timestamptz_send``):
one result row whose fields are the columns as big-endian buffers, in the same row order (one
aggregation sees the rows once, in one order; parallel plans are turned off for the
statement's transaction so no worker splits them). Fetching 2 million rows of seven columns
this way takes about 2 s where the same rows as tuples take 4 s and a binary COPY, which sends a
message per row, 4 s of psycopg's time alone. Values must be non-null (coalesce them): a null
would leave no bytes and shift the rest. Used by the quality figures and the crowd model's answers.
"""

import numpy as np
from django.db import connection, transaction

#: Memory for the statement's hash joins: at 600,000 pairs the default 4 MB spills a join of the
#: judgements to their pairs to disk in 8 batches.
WORK_MEM = "64MB"
#: timestamptz_send counts microseconds from 2000-01-01 UTC; add this for the Unix epoch.
PG_EPOCH_US = 946_684_800 * 1_000_000


def aggregated_columns(sql: str, params: list, types: tuple[str, ...]) -> list[np.ndarray]:
    """The query's one row of string_agg'd binary columns as arrays of the numpy ``types`` (">i8", "?", ...).

    A query over no rows returns empty arrays. Columns of different lengths (a null slipped
    through) raise ValueError rather than misalign.
    """
    with transaction.atomic(), connection.cursor() as dj:
        cur = dj.cursor
        cur.execute(f"SET LOCAL work_mem = '{WORK_MEM}'")
        cur.execute("SET LOCAL max_parallel_workers_per_gather = 0")
        cur.execute(sql, params, binary=True)
        row = cur.fetchone()
    columns = [np.frombuffer(b"" if raw is None else raw, dtype=kind) for raw, kind in zip(row, types, strict=True)]
    if len({len(c) for c in columns}) > 1:
        raise ValueError(f"columns of different lengths: {[len(c) for c in columns]} (is a value null?)")
    return columns
