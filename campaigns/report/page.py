"""The report's page, OUT/report/index.html, rendered from ``page.html.jinja`` beside this module."""

from __future__ import annotations

import json
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
from crtube.controller.figures import pretty_unit, with_unit

from .factors import fmt3
from .figures import Plot


def _is_number(v) -> bool:
    """A cell aligned right: a number, or a summary's "0.25 ± 0.01", "—"."""
    return isinstance(v, (int, float, np.integer, np.floating)) or (
        isinstance(v, str) and re.fullmatch(r"[-+0-9.e ±—]+", v) is not None)


def _table(df: pd.DataFrame, header: list[str] | None = None, **extra) -> dict:
    return {"header": header or [str(c) for c in df.columns],
            "rows": [[(v, _is_number(v)) for v in row] for row in df.itertuples(index=False)], **extra}


def _manifest_rows(manifest: dict) -> list[tuple[str, str]]:
    rows = []
    for k, v in manifest.items():
        if k == "run_ids":
            v = f"{len(v)} run ids"
        rows.append((k, json.dumps(v, indent=1) if isinstance(v, (dict, list)) else str(v)))
    return rows


def write_page(folder: Path, manifest: dict, counts: dict[str, int], axes_rows: pd.DataFrame,
               summary: pd.DataFrame, units: dict[str, str], metrics: list[str], left_out: pd.DataFrame,
               plots: list[Plot], notes: list[str], tables: list[tuple[str, str, pd.DataFrame]]) -> Path:
    """index.html in ``folder``: the manifest, runs by status, the axes, the summary (with units),
    the runs that did not complete, the extra ``tables`` (heading, text, table), the notes and
    every figure."""
    import jinja2
    env = jinja2.Environment(autoescape=True, trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True,
                             undefined=jinja2.StrictUndefined)
    template = env.from_string(resources.files(__package__).joinpath("page.html.jinja").read_text(encoding="utf-8"))
    header = [c if c not in metrics else with_unit(c, pretty_unit(units.get(c))) for c in summary.columns]
    shown = [_table(df.map(lambda v: fmt3(v) if isinstance(v, float) and not math.isnan(v)
                           else ("—" if isinstance(v, float) else v)), heading=heading, text=text)
             for heading, text, df in tables]
    page = template.render(
        name=manifest.get("name", folder.parent.name), description=manifest.get("description"),
        statuses=_table(pd.DataFrame({"status": [*counts, "total"], "runs": [*counts.values(), sum(counts.values())]})),
        axes=_table(axes_rows), summary=_table(summary, header), left_out=_table(left_out), tables=shown, notes=notes,
        figures=[{"png": p.path.name, "svg": p.path.with_suffix(".svg").name, "caption": p.title.replace("\n", " — ")}
                 for p in plots],
        manifest=_manifest_rows(manifest))
    path = folder / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
