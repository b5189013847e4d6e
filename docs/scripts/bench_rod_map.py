"""Print the tables of docs/robustness.md, "The bench rod's map", from a finished run of
campaigns/robustness/bench_rod.toml and its report:

    crtube campaign run campaigns/robustness/bench_rod.toml --out results/robustness/bench_rod --workers 2
    crtube campaign report results/robustness/bench_rod
    python docs/scripts/bench_rod_map.py results/robustness/bench_rod

The largest tip force held per (law, N, h) for each (delay, theta noise), as a fraction of the
bench targets (the campaign's largest level: 0.5 N of respiration and 0.2 N of heartbeat), from
report/amplitude_held.csv; then the analysis' spectral radius and the torque's quality at the
largest force held, and the campaign's wall time from its manifest.
"""

from __future__ import annotations

import argparse
import json
from datetime import datetime
from pathlib import Path

import pandas as pd

RESP = "disturbances.components.resp.amplitude"
DELAY, NOISE = "disturbances.delay_steps", "disturbances.theta_noise"
KEYS = ["controller.law", "plant.segments", "sim.h"]


def _fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


def _range(v: pd.Series, digits: int = 3) -> str:
    v = v.dropna()
    if v.empty:
        return ""
    lo, hi = _fmt(v.min(), digits), _fmt(v.max(), digits)
    return lo if lo == hi else f"{lo}–{hi}"


def _cell(r: pd.Series, top: float) -> str:
    """'0.05 (0.1: diverged)': the largest fraction of the targets held, the first not held and why."""
    if r["first_not_held_status"] == "refused":
        return "refused"
    held = r["largest_held_resp.amplitude"]
    first = r["first_not_held_resp.amplitude"]
    text = "none" if pd.isna(held) else _fmt(held / top)
    return f"{text} (all)" if pd.isna(first) else f"{text} ({_fmt(first / top)}: {r['first_not_held_status']})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path, help="the campaign's output folder (after crtube campaign report)")
    args = ap.parse_args()
    held = pd.read_csv(args.out / "report" / "amplitude_held.csv")
    held[["plant.segments", DELAY]] = held[["plant.segments", DELAY]].astype(int)
    runs = pd.read_parquet(args.out / "runs.parquet", columns=[RESP, "controller.law"])
    top = float(runs[RESP].max())
    if "controller.law" not in held:  # a run of one law: the law is no axis of the report
        held.insert(0, "controller.law", runs["controller.law"].iloc[0])
    combos = sorted(held[[DELAY, NOISE]].drop_duplicates().itertuples(index=False, name=None))
    print("| law | N | h [s] | " + " | ".join(f"delay {d}, θ noise {n:g}" for d, n in combos)
          + " | ρ | torque_hf_rms there [N·m] | torque_step_max | torque_tv |")
    print("|---" * (len(KEYS) + len(combos) + 4) + "|")
    for key, d in held.groupby(KEYS, sort=False):
        cells = [_cell(d[(d[DELAY] == dl) & (d[NOISE] == n)].iloc[0], top) for dl, n in combos]
        law, n_seg, h = key
        print(f"| {law} | {n_seg} | {h:g} | " + " | ".join(cells) + f" | {_range(d['small_signal_rho'], 4)} | "
              f"{_range(d['torque_hf_rms_at_held'])} | {_range(d['torque_step_max_at_held'])} | "
              f"{_range(d['torque_tv_at_held'])} |")
    manifest = json.loads((args.out / "manifest.json").read_text())
    for inv in manifest.get("invocations", []):
        if inv.get("finished"):
            wall = datetime.fromisoformat(inv["finished"]) - datetime.fromisoformat(inv["started"])
            print(f"\ncrtube {' '.join(inv.get('argv', [])[1:])}: {wall.total_seconds():.0f} s of wall time")


if __name__ == "__main__":
    main()
