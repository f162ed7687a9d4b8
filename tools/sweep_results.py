"""A campaign's results file (`mavfleet sweep --out`): one row per run, then the aggregate per grid point.

CSV: a first comment line `# mavfleet sweep fingerprint=F scenario=S`, a header, the runs (kind "run"),
then per grid point the median and the 95th percentile of every figure over its successful runs
(kind "median", "p95"). JSON: {"fingerprint", "scenario", "runs": [...], "aggregate": [...]}. The file is
rewritten whole (to a temporary file, then renamed) after each run, so a campaign stopped by Ctrl-C
or a crash loses at most the runs in flight, and `--resume` skips the ones it holds.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import numpy as np

from mavfleet.tools.sweep import FIGURES, RunSpec

FIRST_COLUMNS = ("kind", "number")
RUN_COLUMNS = ("seed", "status", "error", "wall_s", "solver_failures", "sha256", "record")  # record: sweep --record-dir
RUN_COLUMNS += ("min_distance_pair", "min_distance_t_s", "pairs_below_min_separation")  # who came closest, when
SEPARATION_FIGURES = ("min_distance_m",)  # a run's closest approach (m), aggregated as the others


class ResultsError(ValueError):
    pass


def figure_columns(rows: list[dict]) -> list[str]:
    """Each vehicle's figures against its leader (V1_rms_x_m), then against its slot (V1_slot_rms_x_m), then
    the closest approach's."""

    def key(name: str) -> tuple[int, int, int] | None:
        vehicle, _, figure = name.partition("_")
        slot = figure.startswith("slot_")
        figure = figure.removeprefix("slot_")
        if vehicle[:1] != "V" or not vehicle[1:].isdigit() or figure not in FIGURES:
            return None
        return (slot, int(vehicle[1:]), FIGURES.index(figure))

    names = {k for r in rows for k in r if key(k) is not None}
    present = [f for f in SEPARATION_FIGURES if any(f in r for r in rows)]
    return sorted(names, key=key) + present


def aggregate(rows: list[dict], axes: list[str]) -> list[dict]:
    """Per grid point, the median and the 95th percentile of each figure over its successful runs."""
    out = []
    figures = figure_columns(rows)
    for number in sorted({r["number"] for r in rows}):
        ok = [r for r in rows if r["number"] == number and r["status"] == "ok"]
        if not ok:
            continue
        point = {a: ok[0][a] for a in axes}
        for kind, stat in (("median", np.median), ("p95", lambda a: np.percentile(a, 95))):
            row = {"kind": kind, "number": number, **point, "seed": len(ok)}
            for name in figures:
                values = [float(r[name]) for r in ok if r.get(name, "") != ""]
                row[name] = round(float(stat(values)), 6) if values else ""
            out.append(row)
    return out


def write(path: Path, fingerprint: str, scenario: str, axes: list[str], rows: list[dict]) -> None:
    runs = sorted(rows, key=lambda r: (int(r["number"]), int(r["seed"])))
    agg = aggregate(runs, axes)
    if path.suffix == ".json":
        text = json.dumps({"fingerprint": fingerprint, "scenario": scenario, "axes": axes, "runs": runs,
                           "aggregate": agg}, indent=1)  # fmt: skip
    else:
        columns = [*FIRST_COLUMNS, *axes, *RUN_COLUMNS, *figure_columns(runs)]
        buffer = io.StringIO()
        buffer.write(f"# mavfleet sweep fingerprint={fingerprint} scenario={scenario}\n")
        w = csv.DictWriter(buffer, columns, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in runs:
            w.writerow({"kind": "run", **r})
        for r in agg:
            w.writerow(r)
        text = buffer.getvalue()
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def read(path: Path, fingerprint: str, scenario: str) -> list[dict]:
    """The runs of an existing results file, for --resume; one from another campaign is refused, saying why."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return []
    if path.suffix == ".json":
        try:
            data = json.loads(text)
            theirs, their_scenario, runs = data["fingerprint"], data["scenario"], data["runs"]
        except (ValueError, KeyError, TypeError):
            raise ResultsError(f"--resume: {path} is not a results file of mavfleet sweep") from None
    else:
        first, _, body = text.partition("\n")
        fields = dict(p.split("=", 1) for p in first.split()[3:] if "=" in p)
        if not first.startswith("# mavfleet sweep") or "fingerprint" not in fields:
            raise ResultsError(f"--resume: {path} is not a results file of mavfleet sweep (no fingerprint line)")
        theirs, their_scenario = fields["fingerprint"], fields.get("scenario", "?")
        runs = [_typed(r) for r in csv.DictReader(io.StringIO(body)) if r.get("kind") == "run"]
    if theirs != fingerprint:
        raise ResultsError(f"--resume: {path} holds a campaign of {their_scenario} (fingerprint {theirs}), not of "
                           f"this one ({scenario}, {fingerprint}): another scenario file, other --set "
                           "overrides or other grid keys; give another --out")  # fmt: skip
    return runs


def _typed(row: dict) -> dict:
    """A CSV row with its numbers as numbers again (the axis values stay the strings they were given as)."""
    row = {k: v for k, v in row.items() if k != "kind" and v != ""}
    for name in ("number", "seed", "solver_failures"):
        if name in row:
            row[name] = int(row[name])
    for name in ("wall_s", *figure_columns([row])):
        if name in row:
            row[name] = float(row[name])
    return row


def done_keys(runs: list[dict], axes: list[str]) -> set[tuple[str, ...]]:
    """The runs a resumed campaign skips: those that succeeded (failed ones fly again)."""
    return {(*(str(r[a]) for a in axes), str(r["seed"])) for r in runs if r.get("status") == "ok"}


def pending(specs: list[RunSpec], done: set[tuple[str, ...]]) -> list[RunSpec]:
    return [s for s in specs if s.key not in done]
