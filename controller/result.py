"""The Result of one run, shaped like python-control's response objects."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from .status import Status

UNITS = {"t": "s", "yr1": "rad", "yr2": "rad", "dyr1": "rad/s", "dyr2": "rad/s", "theta1": "rad", "theta2": "rad",
         "omega1": "rad/s", "omega2": "rad/s", "e1": "rad", "e2": "rad", "b_lo1": "rad", "b_hi1": "rad",
         "b_lo2": "rad", "b_hi2": "rad", "eps1": "1", "eps2": "1", "z1": "1", "z2": "1", "s1": "1/s", "s2": "1/s",
         "mu": "1/s", "violated1": "1", "violated2": "1", "u1": "N.m", "u2": "N.m", "d1": "N.m", "d2": "N.m"}
BUILT_IN = "built-in"  # law_path of a built-in law; a plug-in law's is "cfunc" (compiled) or "python" (slow)
CONTROLLER_FMU = "fmu"  # law_path of a run whose controller is an FMU (controller.fmu)
# How a record is encoded: at 1 kHz records the encoding costs as much as a sixth of the loop
# (benchmarks/campaign_throughput.py, docs/performance.md). Dictionaries find nothing to share in
# float signals; snappy costs about what it saves in hashing and writing, and keeps files as small
# as before; statistics only for t (a reader can still skip row groups by time); each column in
# one batch.
PARQUET_OPTIONS = {"use_dictionary": False, "compression": "snappy", "write_statistics": ["t"],
                   "write_batch_size": 1 << 16}


class Result:
    """Time series (decimated by ``sim.record_every``), a ``Status`` with a one-line ``message``,
    the resolved ``scenario``, ``metrics()`` computed on every control step, and (continuous
    path) the integrator's statistics in ``solver``; ``law_path`` says how the law ran."""

    def __init__(self, series: pd.DataFrame, status: Status | str, message: str, scenario, metrics: dict,
                 method: str, solver: dict | None = None, law_path: str = BUILT_IN):
        self.series, self.status, self.message = series, Status(status), message
        self.scenario, self._metrics, self.method = scenario, metrics, method
        self.solver = dict(solver or {})
        self.law_path = law_path

    @property
    def time(self) -> np.ndarray:
        return self.series["t"].to_numpy()

    @property
    def success(self) -> bool:
        return self.status.completed

    def metrics(self) -> dict:
        return dict(self._metrics)

    def to_pandas(self) -> pd.DataFrame:
        return self.series.copy()

    def __repr__(self) -> str:
        return f"Result({self.scenario.name!r}, status={str(self.status)!r}, {len(self.series)} samples: {self.message})"

    def to_parquet(self, path) -> None:
        import pyarrow.parquet as pq
        pq.write_table(self._table(), path, **PARQUET_OPTIONS)

    def parquet_bytes(self):
        """What ``to_parquet`` writes, as a ``pyarrow.Buffer`` in memory (campaign workers hash
        and write it themselves, or send it back)."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        sink = pa.BufferOutputStream()
        pq.write_table(self._table(), sink, **PARQUET_OPTIONS)
        return sink.getvalue()

    def _table(self):
        import pyarrow as pa
        df = self.series
        if len(df.columns) and all(dtype == np.float64 for dtype in df.dtypes):
            # a sampled run's record is one float block: its columns are views, no Series per
            # column; and none holds a null (NaN is a value), which spares the writer its levels
            block = df.to_numpy()
            schema = pa.schema([pa.field(c, pa.float64(), nullable=False) for c in df.columns])
            table = pa.table([block[:, i] for i in range(block.shape[1])], schema=schema)
        else:
            table = pa.table({c: df[c].to_numpy() for c in df.columns})
        meta = {b"crtube.units": json.dumps({c: UNITS.get(c, "1") for c in df.columns}).encode(),
                b"crtube.status": self.status.encode(), b"crtube.message": self.message.encode(),
                b"crtube.scenario": json.dumps(self.scenario.to_dict()).encode(),
                b"crtube.metrics": json.dumps(self._metrics).encode(), b"crtube.method": self.method.encode(),
                b"crtube.solver": json.dumps(self.solver).encode(), b"crtube.law_path": self.law_path.encode(),
                b"crtube.base_dir": json.dumps(self.scenario.base_dir).encode()}
        return table.replace_schema_metadata(meta)

    @classmethod
    def from_parquet(cls, path) -> Result:
        import pyarrow.parquet as pq

        from .scenario import Scenario
        table = pq.read_table(path)
        meta = table.schema.metadata
        sc = Scenario.from_dict(json.loads(meta[b"crtube.scenario"]),
                                base_dir=json.loads(meta.get(b"crtube.base_dir", b"null")))
        return cls(table.to_pandas(), meta[b"crtube.status"].decode(), meta[b"crtube.message"].decode(), sc,
                   json.loads(meta[b"crtube.metrics"]), meta[b"crtube.method"].decode(),
                   json.loads(meta.get(b"crtube.solver", b"{}")), meta.get(b"crtube.law_path", BUILT_IN.encode()).decode())

    @staticmethod
    def units(path) -> dict:
        import pyarrow.parquet as pq
        return json.loads(pq.read_schema(path).metadata[b"crtube.units"])

    def plot(self, path: str | Path | None = None):
        """The paper's figures in one (``figures.tracking_figure``): tracking, the error in its
        tube, the torque and the actor weights, on a matplotlib Figure of its own. Nothing global
        changes (no pyplot, no backend): Jupyter shows the returned Figure as a cell's value;
        ``path`` writes it there (PNG at 110 dpi, or any format matplotlib infers from the name)."""
        from .figures import tracking_figure
        law = self.scenario.controller["law"]
        fig = tracking_figure([(self.series, f"{law} ({self.status})")],
                              f"{self.scenario.name}: {law} — {self.status}", UNITS, weights=True)
        if path is not None:
            fig.savefig(path, dpi=110)
        return fig
