"""`mavfleet logs compare A.mcap B.mcap [...]`: runs side by side, what differs between them and what it did.

Each recording holds the scenario it flew (its TOML and --set overrides) and the run's settings in its metadata:
the settings that differ between the runs are listed (scenario keys flattened to dotted paths, `vehicle[2].params.
MPC_XY_P`, with each run's overrides applied, then the seed, and the law's settings as flown, `flown.mu`, defaults
included), then each vehicle's Table 2 row (eq. 24 from ground
truth, over the whole mission) for each run, with the difference to the first run. `--json` prints the same for
scripts; `--plot DIR` draws each vehicle's formation error over mission time and the tracks, a line per run.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavfleet.logs.analysis import FollowerResult
from mavfleet.logs.reader import LogReader
from mavfleet.logs.spec_checks import SettingError
from mavfleet.tools.formation_run import figures_from_logs, settings
from mavfleet.tools.scenario import Scenario, scenario_from_metadata

# metadata that says where and when a run was, not how it flew
NOT_SETTINGS = {"argv", "wall_clock_start_ns", "wall_clock_start_utc", "python", "scenario", "scenario_toml",
                "scenario_overrides", "frame_origin"}  # fmt: skip
STATS = ("max_x_m", "rms_x_m", "max_y_m", "rms_y_m")


class CompareError(SettingError):
    """A run that cannot be compared: the message names the file."""


@dataclass
class Run:
    path: Path
    label: str  # A, B, ...
    scenario: Scenario
    settings: dict[str, str]
    followers: list[FollowerResult]
    tracks: dict[int, np.ndarray]  # vehicle id -> true north, east (m), yaw (rad) over mission time, shared frame


def load_run(path: str | Path, label: str) -> Run:
    p = Path(path)
    if not p.is_file():
        raise CompareError(f"{p}: no such log")
    meta = LogReader(p).read_metadata().get("mavfleet", {})
    scenario = scenario_from_metadata(meta, str(p))
    found = figures_from_logs(scenario, p, p, [])
    flown = {f"flown.{k}": str(v) for k, v in settings(scenario).__dict__.items()}  # the law's, defaults included
    return Run(p, label, scenario, {**run_settings(meta), **flown}, found.followers, found.tracks)


def run_settings(meta: dict[str, str]) -> dict[str, str]:
    """The run's settings as dotted keys: its scenario's (overrides applied), then the rest of its metadata."""
    out = _flatten(tomllib.loads(meta.get("scenario_toml", "")))
    for item in json.loads(meta.get("scenario_overrides", "[]")):
        key, _, value = item.partition("=")
        out[key.strip()] = value.strip()
    out.update({k: v for k, v in meta.items() if k not in NOT_SETTINGS})
    return out


def _flatten(doc, prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(doc, list) and doc and all(isinstance(x, dict) for x in doc):
        for item in doc:  # [[vehicle]] by its id, the rest by position
            key = item.get("id", doc.index(item) + 1) if isinstance(item, dict) else doc.index(item)
            out.update(_flatten(item, f"{prefix}[{key}]"))
    else:
        out[prefix] = json.dumps(doc) if not isinstance(doc, str) else doc
    return out


def differences(runs: list[Run]) -> dict[str, list[str | None]]:
    """Each setting that is not the same in every run: its value in each (None where a run does not set it)."""
    keys = sorted(set().union(*(r.settings for r in runs)))
    out = {}
    for k in keys:
        values = [r.settings.get(k) for r in runs]
        if len(set(values)) > 1:
            out[k] = values
    return out


def table(runs: list[Run]) -> dict[int, dict[str, dict[str, float]]]:
    """vehicle -> run label -> its whole-mission figures (m)."""
    out: dict[int, dict[str, dict[str, float]]] = {}
    for r in runs:
        for f in r.followers:
            out.setdefault(f.vehicle, {})[r.label] = {s: float(getattr(f.whole, s)) for s in STATS}
    return out


def format_comparison(runs: list[Run]) -> str:
    lines = ["runs:"]
    lines += [f"  {r.label} = {r.path} ({r.scenario.name}, seed {r.settings.get('seed', '?')})" for r in runs]
    diff = differences(runs)
    lines.append("settings that differ:" if diff else "settings that differ: none (the same settings)")
    width = max((len(k) for k in diff), default=0)
    for k, values in diff.items():
        shown = "  ".join(f"{r.label} {_short(v)}" for r, v in zip(runs, values, strict=True))
        lines.append(f"  {k:<{width}}  {shown}")
    lines.append("")
    lines.append("Table 2, whole mission (m, against the slot; the difference to run A below each)")
    lines.append(f"{'vehicle':>7} {'run':>4} {'max|err x|':>10} {'RMS x':>7} {'max|err y|':>10} {'RMS y':>7}")
    first = runs[0].label
    for vehicle, by_run in sorted(table(runs).items()):
        for r in runs:
            row = by_run.get(r.label)
            if row is None:
                lines.append(f"{'V' + str(vehicle):>7} {r.label:>4}  (not in this run)")
                continue
            lines.append(f"{'V' + str(vehicle):>7} {r.label:>4} {row['max_x_m']:10.3f} {row['rms_x_m']:7.3f} "
                         f"{row['max_y_m']:10.3f} {row['rms_y_m']:7.3f}")  # fmt: skip
            if r.label != first and first in by_run:
                d = {s: row[s] - by_run[first][s] for s in STATS}
                lines.append(f"{'':>7} {r.label + '-' + first:>4} {d['max_x_m']:+10.3f} {d['rms_x_m']:+7.3f} "
                             f"{d['max_y_m']:+10.3f} {d['rms_y_m']:+7.3f}")  # fmt: skip
    return "\n".join(lines)


def comparison_json(runs: list[Run]) -> dict:
    return {
        "runs": [{"label": r.label, "path": str(r.path), "scenario": r.scenario.name} for r in runs],
        "differences": {k: dict(zip((r.label for r in runs), v, strict=True)) for k, v in differences(runs).items()},
        "vehicles": {str(v): by_run for v, by_run in sorted(table(runs).items())},
    }


def plot_comparison(runs: list[Run], out_dir: str | Path) -> list[Path]:
    """formation_error_V<k>.png per vehicle (|eq. 24| over mission time, a line per run), and tracks.png (every
    vehicle's true track north over east in the shared frame, a colour per run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for vehicle in sorted(table(runs)):
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for r in runs:
            f = next((f for f in r.followers if f.vehicle == vehicle), None)
            if f is None or f.t_s is None or f.error_ne_m is None:
                continue
            ax.plot(f.t_s, [math.hypot(*e) for e in f.error_ne_m], label=f"{r.label}: {r.path.name}", lw=0.9)
        ax.set(xlabel="mission time (s)", ylabel="|formation error| (m)", title=f"V{vehicle} against its slot")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        path = out / f"formation_error_V{vehicle}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    fig, ax = plt.subplots(figsize=(7, 7))
    for k, r in enumerate(runs):
        colour = f"C{k}"
        for vehicle, track in sorted(r.tracks.items()):
            ax.plot(track[:, 1], track[:, 0], color=colour, lw=0.9, label=f"{r.label}: {r.path.name}" if
                    vehicle == min(r.tracks) else None)  # fmt: skip
            ax.annotate(f"V{vehicle}", (track[0, 1], track[0, 0]), color=colour, fontsize=8)
    ax.set(xlabel="east (m)", ylabel="north (m)", title="tracks (ground truth, shared frame)", aspect="equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    path = out / "tracks.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    files.append(path)
    return files


def _short(value: str | None) -> str:
    if value is None:
        return "(unset)"
    return value if len(value) <= 40 else value[:37] + "..."
