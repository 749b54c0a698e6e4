"""Human-readable tables for the CLI (millimetres and degrees, labelled); JSON stays SI."""

from __future__ import annotations

import numpy as np


def _mm(v) -> str:
    return "-" if v is None else f"{v * 1e3:9.4f}"


def _deg(v) -> str:
    return "-" if v is None else f"{np.degrees(v):9.4f}"


def experiment_table(res: dict) -> str:
    n = res["runs"]
    lines = [f"Cranfield experiment: {n} runs, seed {res['seed']}, method {res['method']}, "
             f"noise {res['noise']['name']}, solver told {res['noise']['told']['name']}",
             "",
             f"{'part':<18} {'right':>7} {'conf&wrong':>10}   "
             f"{'before: position mm (median / p95 / max)':<42} {'angle deg (median / p95 / max)':<36}",
             f"{'':<18} {'':>7} {'':>10}   "
             f"{'after (right placements only)':<42}"]
    for name, p in res["parts"].items():
        b, a = p["before"], p["after"]
        lines.append(f"{name:<18} {p['correct_rate']:7.1%} {p['confident_wrong_rate']:10.1%}   "
                     f"{_mm(b['position']['median'])} {_mm(b['position']['p95'])} {_mm(b['position']['max'])}"
                     f"       {_deg(b['angle']['median'])} {_deg(b['angle']['p95'])} {_deg(b['angle']['max'])}")
        lines.append(f"{'':<18} {'':>7} {'':>10}   "
                     f"{_mm(a['position']['median'])} {_mm(a['position']['p95'])} {_mm(a['position']['max'])}"
                     f"       {_deg(a['angle']['median'])} {_deg(a['angle']['p95'])} {_deg(a['angle']['max'])}")
    o = res["overall"]
    lo, hi = o["correct_rate_95"]
    clo, chi = o["confident_wrong_rate_95"]
    lines += ["",
              f"overall: {o['placements']} placements, right {o['correct_rate']:.2%} (95% {lo:.2%} .. {hi:.2%}), "
              f"confident and wrong {o['confident_wrong_rate']:.2%} (95% {clo:.2%} .. {chi:.2%})"]
    mx = o["max_error_right"]
    if mx["position"] is not None:
        lines.append(f"largest error of a right placement: {mx['position']:.3g} m, {mx['angle']:.3g} rad")
    lines += ["", "reliability: confidence bin   placements   mean confidence   right"]
    for b in o["reliability"]:
        if b["placements"]:
            lines.append(f"             [{b['bin'][0]:.2f}, {b['bin'][1]:.2f})   {b['placements']:10d}   "
                         f"{b['mean_confidence']:15.3f}   {b['right_rate']:.3f}")
    return "\n".join(lines) + "\n"


def correction_table(doc: dict) -> str:
    lines = [f"{'instance':<20} {'status':<15} {'confidence':>10} {'moved mm':>9} {'turned deg':>10}  free / constraints"]
    for name, pc in doc["parts"].items():
        res = pc.get("residual") or {}
        moved = "-" if not res else f"{res['position'] * 1e3:9.3f}"
        turned = "-" if not res else f"{np.degrees(res['angle']):10.3f}"
        free = ",".join(pc["free"]) or "none"
        lines.append(f"{name:<20} {pc['status']:<15} {pc['confidence']:10.3f} {moved:>9} {turned:>10}  "
                     f"{free} / {len(pc['constraints'])}" + (f"  ({pc['reason']})" if pc.get("reason") else ""))
    return "\n".join(lines) + "\n"
