"""Reading a recording back (tests, tools): its rows for some entities, as a pyarrow table."""

from __future__ import annotations

from pathlib import Path

import rerun as rr


def read_recording(path: str | Path, contents: list[str], index: str = "sim_time"):
    """The recording's rows for the entity patterns (e.g. "/signals/dtau/**"), as a pyarrow
    table with one column per entity and component, read back through a Rerun server on
    127.0.0.1 (rerun-sdk 0.41: the catalog API; the old rerun.dataframe is gone)."""
    with rr.server.Server(host="127.0.0.1", datasets={"run": [str(path)]}) as server:
        ds = server.client().get_dataset("run")
        return ds.filter_contents(contents).reader(index=index).to_arrow_table()
