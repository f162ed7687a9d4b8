"""`mavfleet logs plot`: PNG figures of a recorded flight, the paper's and PX4 Flight Review's essentials.

    written, report = plot_log("run.mcap", Path("run_plots"))

- xy.png: every vehicle's true track in the shared frame, the reference (V0) and the slots
  (the paper's Figs. 9-10);
- formation_error.png: eq. (24) from ground truth against mission time, phases T1... shaded
  (Figs. 11-12);
- altitude.png, attitude.png (roll, pitch, yaw with their setpoints), rates.png (with setpoints),
  velocity.png (with the trajectory setpoint's velocity), rotors.png (rotor commands);
- on every time plot, the flight mode shaded and the vehicle's events marked.

The scenario comes from the log's metadata (or --scenario); without one, the figures that need
it (the reference, the slots, the formation error) are left out and the others drawn. Needs the
`plot` extra (matplotlib), drawn headless with the Agg backend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavfleet.logs.export import ExportError, Selection
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane
from mavfleet.logs.reader import LogReader, ReadReport
from mavfleet.logs.schemas import events_topic, state_topic

MODE_COLOURS = {"OFFBOARD": "#d8ecff", "POSCTL": "#e6f5d0", "AUTO.LAND": "#fde0c5", "AUTO.TAKEOFF": "#fff3b0",
                "AUTO.LOITER": "#efe0ff", "AUTO.MISSION": "#ffe0ef", "AUTO.RTL": "#ffd6d6"}  # fmt: skip


@dataclass
class VehicleSeries:
    """One vehicle's recorded state, as arrays over log time (s since boot)."""

    t_s: list[float] = field(default_factory=list)
    ned: list[list[float]] = field(default_factory=list)
    lat_lon_alt: list[tuple[float, float, float]] = field(default_factory=list)
    euler: list[list[float]] = field(default_factory=list)
    euler_sp: list[list[float]] = field(default_factory=list)
    rates: list[list[float]] = field(default_factory=list)
    rates_sp: list[list[float]] = field(default_factory=list)
    velocity: list[list[float]] = field(default_factory=list)
    velocity_sp: list[list[float]] = field(default_factory=list)
    rotors: list[list[float]] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        def a(rows, width):
            return np.asarray(rows, dtype=float).reshape(-1, width)

        out = {
            "t": np.asarray(self.t_s),
            "ned": a(self.ned, 3),
            "lla": a(self.lat_lon_alt, 3),
            "euler": a(self.euler, 3),
            "euler_sp": a(self.euler_sp, 3),
            "rates": a(self.rates, 3),
            "rates_sp": a(self.rates_sp, 3),
            "velocity": a(self.velocity, 3),
            "velocity_sp": a(self.velocity_sp, 3),
            "rotors": a(self.rotors, len(self.rotors[0]) if self.rotors else 4),
        }
        for key in ("euler", "euler_sp"):  # yaw in (-pi, pi], as a GCS shows it
            out[key][:, 2] = (out[key][:, 2] + np.pi) % (2 * np.pi) - np.pi
        return out  # fmt: skip


def _nan(values, width: int = 3) -> list[float]:
    if values is None:
        return [np.nan] * width
    return [np.nan if v is None else v for v in values]


def read_series(path: str | Path, sel: Selection) -> tuple[dict[int, VehicleSeries], LogReader]:
    log = LogReader(path)
    series: dict[int, VehicleSeries] = {}

    def wanted(topic: str) -> bool:
        return (topic.endswith("/state") or topic.endswith("/events")) and sel.vehicle_ok(topic)

    present = set()
    for m in log.messages(wanted):
        vid = int(m.topic.split("/")[1][len("vehicle") :])
        present.add(vid)
        if not sel.time_ok(m.log_time_ns):
            continue
        v = series.setdefault(vid, VehicleSeries())
        if m.topic == state_topic(vid):
            s = m.decode()
            v.t_s.append(m.log_time_ns * 1e-9)
            v.ned.append(s["position_ned_m"])
            v.lat_lon_alt.append((s["lat_deg"], s["lon_deg"], s["alt_m"]))
            v.euler.append(s["euler_rad"])
            v.euler_sp.append(_nan(s.get("euler_sp_rad")))
            v.rates.append(s["rates_frd_rad_s"])
            v.rates_sp.append(_nan(s.get("rates_sp_frd_rad_s")))
            v.velocity.append(s["velocity_ned_m_s"])
            v.velocity_sp.append(_nan(s.get("velocity_sp_ned_m_s")))
            v.rotors.append(s["rotor_commands"])
            v.modes.append(s["mode"] if s["armed"] else "DISARMED")
        elif m.topic == events_topic(vid):
            v.events.append((m.log_time_ns * 1e-9, m.decode()["message"]))
    sel.check_vehicles(present, Path(path))
    return {k: series[k] for k in sorted(series) if series[k].t_s}, log


def plot_log(
    path: str | Path, out: Path, sel: Selection | None = None, scenario_arg: str | None = None, overrides=()
) -> tuple[list[Path], ReadReport]:
    """Draw every figure into `out` (made if missing); returns the files written and the read's report."""
    sel = sel or Selection()
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ExportError("logs plot needs matplotlib: pip install 'mavfleet[plot]'") from None
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{out}: cannot make the output folder: {exc.strerror}") from None
    series, log = read_series(path, sel)
    scenario = _scenario(log, path, scenario_arg, overrides)
    arrays = {vid: s.arrays() for vid, s in series.items()}
    written: list[Path] = []

    def save(fig, name: str) -> None:
        target = out / name
        try:
            fig.savefig(target, dpi=110)
        except OSError as exc:
            raise ExportError(f"{target}: cannot write it: {exc.strerror}") from None
        finally:
            plt.close(fig)
        written.append(target)

    origin = scenario.formation.origin if scenario is not None else _origin(log, arrays)
    frame = LocalTangentPlane(origin) if origin is not None else None
    save(_xy(plt, arrays, frame, scenario, path), "xy.png")
    start_s = _mission_start_s(scenario, path)
    if start_s is not None:
        save(_formation_error(plt, scenario, path), "formation_error.png")
    for name, unit, values, setpoints, labels, title in TIME_PLOTS:
        save(_time_plot(plt, series, arrays, unit, values, setpoints, labels, title, start_s), name)
    return written, log.report


def _mission_start_s(scenario, path) -> float | None:
    """Mission time 0 in the log's time (s), as the figures take it (tools.formation_run); None without a
    scenario or a mission in the log (a fleet flown without the daemon)."""
    from mavfleet.tools.formation_run import mission_start_from_logs

    if scenario is None:
        return None
    try:
        return mission_start_from_logs(scenario, path, path) * 1e-6
    except ValueError:
        return None


def _columns(key: str):
    return lambda a: list(a[key].T)


TIME_PLOTS = (  # file, unit, values, setpoints (or None), one label per row, title
    ("altitude.png", "m", lambda a: [-a["ned"][:, 2]], None, ["altitude above home"], "altitude"),
    ("attitude.png", "rad", _columns("euler"), _columns("euler_sp"), ["roll", "pitch", "yaw"],
     "attitude (truth) and its setpoint (dashed)"),
    ("rates.png", "rad/s", _columns("rates"), _columns("rates_sp"), ["roll rate", "pitch rate", "yaw rate"],
     "body rates (FRD, truth) and their setpoint (dashed)"),
    ("velocity.png", "m/s", _columns("velocity"), _columns("velocity_sp"), ["north", "east", "down"],
     "velocity (NED, truth) and the trajectory setpoint's (dashed)"),
    ("rotors.png", "0..1", _columns("rotors"), None, [f"rotor {i + 1}" for i in range(4)], "rotor commands"),
)  # fmt: skip


def _scenario(log: LogReader, path, scenario_arg, overrides):
    from mavfleet.tools.scenario import ScenarioError, load_scenario, scenario_from_metadata, with_overrides

    if scenario_arg:
        return load_scenario(scenario_arg, overrides)
    try:
        return with_overrides(scenario_from_metadata(log.metadata.get("mavfleet", {}), str(path)), overrides)
    except ScenarioError:
        return None


def _origin(log: LogReader, arrays) -> GeodeticPoint | None:
    text = log.metadata.get("mavfleet", {}).get("frame_origin")
    if text:
        return GeodeticPoint.parse(text)
    first = next(iter(arrays.values()), None)
    return GeodeticPoint(*first["lla"][0]) if first is not None and len(first["lla"]) else None


def _xy(plt, arrays, frame, scenario, path):
    fig, ax = plt.subplots(figsize=(8, 7))
    if scenario is not None:
        ref = scenario.formation.reference
        pts = np.asarray([ref.sample(t)[0] for t in np.arange(0.0, ref.duration_s, 0.5)])
        ax.plot(pts[:, 1], pts[:, 0], "k--", lw=1, label="reference (V0)")
    tracks, colours = {}, {}
    for vid, a in arrays.items():
        if frame is None or not len(a["lla"]):
            continue
        n, e, _ = frame.to_ned(a["lla"][:, 0], a["lla"][:, 1], a["lla"][:, 2])
        tracks[vid] = (n, e)
        colours[vid] = ax.plot(e, n, lw=1.2, label=f"V{vid}", zorder=2)[0].get_color()
    if scenario is not None:  # a slot as a wide pale band in its vehicle's colour, under the thin track
        for v in scenario.formation.vehicles:
            if v.leader and v.leader in tracks and v.id in tracks:
                n, e = tracks[v.leader]
                ax.plot(e - v.offset_m[1], n - v.offset_m[0], "-", lw=5, alpha=0.3, color=colours[v.id], zorder=1,
                        solid_capstyle="round", label=f"V{v.id}'s slot (V{v.leader} + offset)")  # fmt: skip
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{Path(path).name}: true tracks, shared frame")
    fig.tight_layout()
    return fig


def _formation_error(plt, scenario, path):
    from mavfleet.tools.formation_run import errors_from_logs

    rows = errors_from_logs(scenario, path, path)
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 2.6 * len(rows)), sharex=True, squeeze=False)
    for ax, r in zip(axes[:, 0], rows, strict=True):
        for k, p in enumerate(scenario.formation.reference.phases()):
            if k % 2 == 0:
                ax.axvspan(p.start_s, p.end_s, color="0.93", lw=0)
            ax.text((p.start_s + p.end_s) / 2, 1.0, p.name.split()[0], transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=7)  # fmt: skip
        ax.plot(r.t_s, r.error_ne_m[:, 0], lw=0.8, label="x (north)")
        ax.plot(r.t_s, r.error_ne_m[:, 1], lw=0.8, label="y (east)")
        ax.set_ylabel(f"V{r.vehicle} - V{r.leader} (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("mission time (s)")
    fig.suptitle("formation error, eq. (24), from ground truth")
    fig.tight_layout()
    return fig


def _time_plot(plt, series, arrays, unit, values, setpoints, names, title, start_s: float | None):
    """One row per value against mission time (the formation error's axis; boot time on the top axis), or log
    time when the log has no mission; the first vehicle's flight modes shaded (a legend of them) and its events
    numbered on the top row and listed to the right."""
    from matplotlib.patches import Patch

    shift = start_s or 0.0  # log time of the plotted time 0
    n = len(names)
    fig, axes = plt.subplots(n, 1, figsize=(13, 2.2 * n + 0.8), sharex=True, squeeze=False)
    for vid, a in arrays.items():
        t = a["t"] - shift
        if not len(t):
            continue
        for k, y in enumerate(values(a)):
            line = axes[k, 0].plot(t, y, lw=0.8, label=f"V{vid}")[0]
            if setpoints is not None:
                axes[k, 0].plot(t, setpoints(a)[k], "--", lw=0.7, color=line.get_color())
    vid, first = next(iter(series.items()), (None, None))
    shaded: list[str] = []
    for k, name in enumerate(names):
        ax = axes[k, 0]
        ax.set_ylabel(f"{name} ({unit})" if unit else name, fontsize=8)
        ax.grid(True, alpha=0.3)
        if first is not None:
            shaded = _shade_modes(ax, np.asarray(first.t_s) - shift, first.modes)
            for t, _ in first.events:
                ax.axvline(t - shift, color="0.5", lw=0.5, ls=":")
    top = axes[0, 0]
    if first is not None and first.events:
        listed, level, last_t = [], 0, -np.inf
        close_s = 0.012 * (first.t_s[-1] - first.t_s[0])  # labels nearer than this would overlap: staggered
        for number, (t, text) in enumerate(first.events, start=1):
            level = (level + 1) % 4 if t - last_t < close_s else 0
            last_t = t
            top.text(t - shift, 0.97 - 0.12 * level, str(number), fontsize=6, ha="center", va="top", color="0.2",
                     transform=top.get_xaxis_transform(), bbox={"boxstyle": "round,pad=0.15", "fc": "white",
                                                                "ec": "0.6", "lw": 0.4})  # fmt: skip
            listed.append(f"{number:>2} {t - shift:6.1f} s  {text[:38]}")
        fig.text(0.79, 0.93, f"V{vid}'s events:\n" + "\n".join(listed), fontsize=6, va="top", family="monospace")
    handles, _ = top.get_legend_handles_labels()
    modes = [Patch(color=MODE_COLOURS[m], label=m) for m in shaded]
    top.legend(handles=handles + modes, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7,
               title=f"shading: V{vid}'s mode" if modes else None, title_fontsize=7)  # fmt: skip
    if start_s is not None:
        axes[-1, 0].set_xlabel("mission time (s)")
        boot = top.secondary_xaxis("top", functions=(lambda x: x + shift, lambda x: x - shift))
        boot.set_xlabel("log time (s since boot)", fontsize=7)
        boot.tick_params(labelsize=6)
    else:
        axes[-1, 0].set_xlabel("log time (s since boot): no mission in this log")
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.0, 0.78, 1.0))
    return fig


def _shade_modes(ax, t: np.ndarray, modes: list[str]) -> list[str]:
    """Each stretch of a mode that has a colour shaded; the modes shaded, in the order they first came."""
    start, shaded = 0, []
    for i in range(1, len(modes) + 1):
        if i == len(modes) or modes[i] != modes[start]:
            colour = MODE_COLOURS.get(modes[start])
            if colour is not None:
                ax.axvspan(t[start], t[i - 1], color=colour, lw=0, zorder=0)
                if modes[start] not in shaded:
                    shaded.append(modes[start])
            start = i
    return shaded
