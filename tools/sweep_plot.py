"""`mavfleet sweep --plot DIR`: Table 3 as heat maps, RMS and max error against (rho, mu), one figure per
horizon and follower, each cell the median over the seeds with the 5th-95th percentile spread below it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

RHO, MU, HORIZON = "mpc.rho_x+mpc.rho_y", "mpc.mu", "mpc.horizon"
PANELS = (("RMS", ("rms_x_m", "rms_y_m")), ("max |error|", ("max_x_m", "max_y_m")))


def plot(rows: list[dict], axes: list[str], folder: Path) -> list[Path]:
    """PNG files written to folder; the grid must sweep rho (rho_x+rho_y together) and mu."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if RHO not in axes or MU not in axes:
        raise ValueError(f"--plot: the grid must sweep {RHO} and {MU} (Table 3's axes); it sweeps {', '.join(axes)}")
    folder.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r["status"] == "ok"]
    rhos = sorted({r[RHO] for r in ok}, key=float)
    mus = sorted({r[MU] for r in ok}, key=float)
    horizons = sorted({r[HORIZON] for r in ok}, key=float) if HORIZON in axes else [None]
    followers = sorted({int(k[1:].split("_")[0]) for r in ok for k in r if k.startswith("V") and k.endswith("rms_x_m")})
    written = []
    for h in horizons:
        for v in followers:
            fig, panels = plt.subplots(1, 2, figsize=(10, 4.2))
            for ax, (title, names) in zip(panels, PANELS, strict=True):
                grid = np.full((len(mus), len(rhos)), np.nan)
                spread = [["" for _ in rhos] for _ in mus]
                for i, mu in enumerate(mus):
                    for j, rho in enumerate(rhos):
                        cell = [max(float(r[f"V{v}_{names[0]}"]), float(r[f"V{v}_{names[1]}"])) for r in ok
                                if r[RHO] == rho and r[MU] == mu and (h is None or r[HORIZON] == h)]  # fmt: skip
                        if cell:
                            grid[i, j] = np.median(cell)
                            lo, hi = np.percentile(cell, [5, 95])
                            spread[i][j] = f"{grid[i, j]:.3f}\n[{lo:.3f}, {hi:.3f}]"
                image = ax.imshow(grid, cmap="viridis_r", origin="lower", aspect="auto")
                fig.colorbar(image, ax=ax, label="m (larger of x, y)")
                for i in range(len(mus)):
                    for j in range(len(rhos)):
                        light = np.isfinite(grid[i, j]) and image.norm(grid[i, j]) < 0.5  # yellow end of viridis_r
                        ax.text(j, i, spread[i][j], ha="center", va="center", fontsize=8,
                                color="black" if light else "white")  # fmt: skip
                ax.set_xticks(range(len(rhos)), rhos)
                ax.set_yticks(range(len(mus)), mus)
                ax.set_xlabel("rho")
                ax.set_ylabel("mu")
                ax.set_title(f"V{v} {title}" + (f", h = {h}" if h is not None else ""))
            seeds = len({r["seed"] for r in ok})
            fig.suptitle(f"Table 3: median over {seeds} seeds [5th, 95th percentile]")
            fig.tight_layout()
            path = folder / (f"table3_V{v}" + (f"_h{h}" if h is not None else "") + ".png")
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)
    return written
