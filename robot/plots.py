"""The RF experiment's figure (Figure 4 of the seed paper) as a PNG file (matplotlib, no screen needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def write_plot(result: dict[str, Any], path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    delays = sorted({p["delay_sigma_px"] for p in result["points"]})
    for i, dl in enumerate(delays):
        pts = [p for p in result["points"] if p["delay_sigma_px"] == dl]
        x = [p["angle_sigma_deg"] for p in pts]
        color = f"C{i}"
        ax.plot(x, [p["sigma_r_over_R"] for p in pts], "o-", color=color, label=f"delay noise {dl:g} px")
        ax.plot(x, [p["bound"] for p in pts], "--", color=color, alpha=0.7)
    ax.set_xlabel("angle noise sigma (deg)")
    ax.set_ylabel("relative distance error sigma_r / R")
    ax.set_title(f"single-receiver RF localisation, {result['runs']} runs per point (dashed: linearised bound)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
