"""The seed paper's figures for the Cranfield experiment, as PNG files (matplotlib, no screen needed).

Per part: the distance error before (cross) and after (dot) correction against the run index, and the
relative roll, pitch and yaw errors likewise. Millimetres and degrees, labelled.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def write_plots(result: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """One PNG per part from `run_experiment`'s result (its "runs_data"); returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = result["runs_data"]
    paths = []
    for name in runs[0] if runs else {}:
        recs = [r[name] for r in runs]
        idx = np.arange(len(recs))
        before_d = np.array([r["before"][0] for r in recs]) * 1e3
        before_rpy = np.degrees(np.array([r["before"][2] for r in recs]))
        after = [r["after"] for r in recs]
        ok = np.array([a is not None for a in after])
        after_d = np.array([a[0] if a else np.nan for a in after]) * 1e3
        after_rpy = np.degrees(np.array([a[2] if a else [np.nan] * 3 for a in after]))
        fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
        series = [("distance error (mm)", before_d, after_d)] + [
            (f"relative {lbl} error (deg)", before_rpy[:, i], after_rpy[:, i])
            for i, lbl in enumerate(("roll", "pitch", "yaw"))
        ]
        for ax, (label, b, a) in zip(axes, series, strict=True):
            ax.plot(idx, b, "x", color="tab:red", label="before", markersize=4)
            ax.plot(idx[ok], a[ok], ".", color="tab:blue", label="after")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right")
        axes[0].set_title(
            f"{name}: {result['method']} on {result['noise']['name']} noise, "
            f"{result['parts'][name]['correct_rate']:.1%} right"
        )
        axes[-1].set_xlabel("run")
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def write_scale_plot(sizes: list[int], seconds: list[list[float]], path: str | Path, title: str = "") -> Path:
    """Correction time (ms: median and spread of each size's runs) against the instance count, with the
    line through the smallest size's time per instance (linear cost); log-log axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.asarray(sizes, float)
    med = np.array([np.median(s) for s in seconds]) * 1e3
    lo = np.array([np.min(s) for s in seconds]) * 1e3
    hi = np.array([np.max(s) for s in seconds]) * 1e3
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.errorbar(n, med, yerr=[med - lo, hi - med], fmt="o-", capsize=3, label="compiled correction (median, range)")
    ax.plot(n, med[0] / n[0] * n, "k--", lw=0.8, label="linear in the instance count")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("instances")
    ax.set_ylabel("time per correction (ms)")
    ax.set_title(title or "Correction time against assembly size")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    out = Path(path)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
