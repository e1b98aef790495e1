"""The training curve of an RL run: episode return and final goal distance from ``monitor.csv``."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["plot_training_curve", "read_monitor"]


def read_monitor(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Columns of an SB3 monitor CSV (``#`` header line skipped; repeated headers of a
    resumed run are dropped), plus ``timesteps``: the cumulative episode lengths."""
    with open(path, encoding="utf-8") as f:
        lines = [line.strip() for line in f if line.strip() and not line.startswith("#")]
    if not lines:
        return {"r": np.zeros(0), "l": np.zeros(0), "timesteps": np.zeros(0)}
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:] if line.split(",") != header]
    cols = {k: np.array([float(r[i]) if r[i] else np.nan for r in rows])
            for i, k in enumerate(header)}
    cols["timesteps"] = np.cumsum(cols["l"]) if rows else np.zeros(0)
    return cols


def _rolling(x: np.ndarray, n: int) -> np.ndarray:
    if x.size == 0:
        return x
    c = np.cumsum(np.insert(x, 0, 0.0))
    k = np.minimum(np.arange(1, x.size + 1), n)
    return (c[1:] - c[np.arange(1, x.size + 1) - k]) / k


def plot_training_curve(monitor_csv: str | os.PathLike[str], out_png: str | os.PathLike[str],
                        *, title: str = "", window: int = 50) -> str:
    """Writes a two-panel PNG (return, final goal distance; rolling means over `window`
    episodes) against timesteps and returns its path.

    Raises:
        ImportError: Without matplotlib (extra ``render``).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise ImportError("the training curve needs matplotlib: pip install 'tsymp[render]'") \
            from err
    cols = read_monitor(monitor_csv)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    t = cols["timesteps"]
    axes[0].plot(t, cols["r"], ".", alpha=0.15, ms=2)
    axes[0].plot(t, _rolling(cols["r"], window))
    axes[0].set_yscale("symlog", linthresh=1.0)  # early crashes dwarf the late returns
    axes[0].set(xlabel="timesteps", ylabel="episode return", title="return")
    if "final_goal_distance" in cols:
        g = cols["final_goal_distance"]
        axes[1].semilogy(t, g, ".", alpha=0.15, ms=2)
        axes[1].semilogy(t, _rolling(g, window))
    axes[1].set(xlabel="timesteps", ylabel="final distance to goal", title="goal distance")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return os.fspath(out_png)
