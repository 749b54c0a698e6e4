"""Every human-readable table of the CLI (millimetres and degrees, labelled); JSON stays SI."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from cadloc.cad.model import PartFeatures


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{v * 1e3:9.4f}"


def _deg(v: float | None) -> str:
    return "-" if v is None else f"{np.degrees(v):9.4f}"


def experiment_table(res: dict[str, Any]) -> str:
    n = res["runs"]
    lines = [
        f"Cranfield experiment: {n} runs, seed {res['seed']}, method {res['method']}, "
        f"noise {res['noise']['name']}, solver told {res['noise']['told']['name']}",
        "",
        f"{'part':<18} {'right':>7} {'conf&wrong':>10}   "
        f"{'before: position mm (median / p95 / max)':<42} {'angle deg (median / p95 / max)':<36}",
        f"{'':<18} {'':>7} {'':>10}   {'after (right placements only)':<42}",
    ]
    for name, p in res["parts"].items():
        b, a = p["before"], p["after"]
        lines.append(
            f"{name:<18} {p['correct_rate']:7.1%} {p['confident_wrong_rate']:10.1%}   "
            f"{_mm(b['position']['median'])} {_mm(b['position']['p95'])} {_mm(b['position']['max'])}"
            f"       {_deg(b['angle']['median'])} {_deg(b['angle']['p95'])} {_deg(b['angle']['max'])}"
        )
        lines.append(
            f"{'':<18} {'':>7} {'':>10}   "
            f"{_mm(a['position']['median'])} {_mm(a['position']['p95'])} {_mm(a['position']['max'])}"
            f"       {_deg(a['angle']['median'])} {_deg(a['angle']['p95'])} {_deg(a['angle']['max'])}"
        )
    o = res["overall"]
    lo, hi = o["correct_rate_95"]
    clo, chi = o["confident_wrong_rate_95"]
    lines += [
        "",
        f"overall: {o['placements']} placements, right {o['correct_rate']:.2%} (95% {lo:.2%} .. {hi:.2%}), "
        f"confident and wrong {o['confident_wrong_rate']:.2%} (95% {clo:.2%} .. {chi:.2%})",
    ]
    mx = o["max_error_right"]
    if mx["position"] is not None:
        lines.append(f"largest error of a right placement: {mx['position']:.3g} m, {mx['angle']:.3g} rad")
    lines += ["", "reliability: confidence bin   placements   mean confidence   right"]
    for b in o["reliability"]:
        if b["placements"]:
            lines.append(
                f"             [{b['bin'][0]:.2f}, {b['bin'][1]:.2f})   {b['placements']:10d}   "
                f"{b['mean_confidence']:15.3f}   {b['right_rate']:.3f}"
            )
    return "\n".join(lines) + "\n"


def correction_table(doc: dict[str, Any]) -> str:
    lines = [
        f"{'instance':<20} {'status':<15} {'confidence':>10} {'moved mm':>9} {'turned deg':>10}  free / constraints"
    ]
    for name, pc in doc["parts"].items():
        res = pc.get("residual") or {}
        moved = "-" if not res else f"{res['position'] * 1e3:9.3f}"
        turned = "-" if not res else f"{np.degrees(res['angle']):10.3f}"
        free = ",".join(pc["free"]) or "none"
        lines.append(
            f"{name:<20} {pc['status']:<15} {pc['confidence']:10.3f} {moved:>9} {turned:>10}  "
            f"{free} / {len(pc['constraints'])}" + (f"  ({pc['reason']})" if pc.get("reason") else "")
        )
    return "\n".join(lines) + "\n"


def features_table(parts: Iterable[PartFeatures]) -> str:
    """A human-readable summary of PartFeatures (millimetres and degrees, labelled)."""
    lines = []
    for p in parts:
        lines.append(f"{p.name}  (product {p.product}, id {p.id}, source units {p.source_units})")
        com = ", ".join(f"{c * 1e3:.2f}" for c in p.mass.center_of_mass)
        sym = "continuous" if p.symmetry.continuous is not None else f"order {p.symmetry.order}"
        lines.append(f"  volume {p.mass.volume * 1e9:.1f} mm^3   centre of mass ({com}) mm   symmetry {sym}")
        lines.append(
            f"  planes {len(p.planes)}  resting {len(p.resting_planes)}  holes {len(p.holes)}  "
            f"polygonal holes {len(p.polygonal_holes)}  pegs {len(p.pegs)}  axes {len(p.axes)}"
        )
        if p.holes:
            lines.append("  hole        dia mm   depth mm  through  openings (countersink / counterbore dia mm)")
        for h in p.holes:
            mouths = []
            for o in h.openings:
                bits = []
                if o.countersink:
                    bits.append(f"csk {2e3 * o.countersink.radius:.2f}")
                if o.counterbore:
                    bits.append(f"cbore {2e3 * o.counterbore.radius:.2f}")
                mouths.append("+".join(bits) or "plain")
            lines.append(
                f"  {h.id:<10} {2e3 * h.radius:8.3f} {1e3 * h.depth:9.3f}  {'yes' if h.through else 'no':<7}  "
                + ", ".join(mouths)
            )
        for ph in p.polygonal_holes:
            lines.append(
                f"  {ph.id:<10} {ph.sides}-sided {1e3 * ph.width:.2f} x {1e3 * ph.height:.2f} mm, "
                f"corner R{1e3 * ph.corner_radius:.2f}, depth {1e3 * ph.depth:.2f} mm, "
                f"{'through' if ph.through else 'blind'}"
            )
        for g in p.pegs:
            size = (
                f"dia {2e3 * (g.radius or 0.0):.2f}"
                if g.shape == "round"
                else f"{1e3 * (g.width or 0.0):.2f} x {1e3 * (g.height or 0.0):.2f}"
            )
            lines.append(f"  {g.id:<10} {g.shape} peg {size} mm, length {1e3 * g.length:.2f} mm")
        lines.append("")
    return "\n".join(lines)


def trajectory_table(trajectory: list[dict[str, Any]], accepted: int, rejected: int) -> str:
    """About 40 rows of a fused trajectory (m, mm and degrees), then the gate counts."""
    lines = [f"{'t s':>10} {'x m':>10} {'y m':>10} {'yaw deg':>9} {'sd x mm':>8} {'sd y mm':>8} {'sd yaw deg':>10}"]
    step = max(1, len(trajectory) // 40)
    for e in trajectory[::step] + ([trajectory[-1]] if trajectory else []):
        c = e["covariance"]
        lines.append(
            f"{e['t']:10.3f} {e['x']:10.4f} {e['y']:10.4f} {math.degrees(e['yaw']):9.2f} "
            f"{1e3 * math.sqrt(c[0][0]):8.1f} {1e3 * math.sqrt(c[1][1]):8.1f} "
            f"{math.degrees(math.sqrt(c[2][2])):10.3f}"
        )
    lines.append(f"fixes accepted {accepted}, rejected by the gates {rejected}")
    return "\n".join(lines) + "\n"


def evaluation_table(res: dict[str, Any], interval: float) -> str:
    """ATE, RPE and NEES of a replay against ground truth (mm)."""
    lines = [
        f"ATE {res['ate'] * 1e3:.1f} mm, RPE over {interval:g} s {res['rpe'] * 1e3:.1f} mm, "
        f"final error {res['final_error'] * 1e3:.1f} mm, {res['samples']} samples"
    ]
    n = res.get("nees", {})
    if n:
        lines.append(
            f"NEES mean {n['mean']:.2f} (3 dof; 95% band for the mean {n['bounds_95'][0]:.2f} .. "
            f"{n['bounds_95'][1]:.2f}), {n['inside_95']:.1%} of samples under their 95% bound"
        )
    return "\n".join(lines) + "\n"


def rf_table(res: dict[str, Any]) -> str:
    """The RF experiment: sigma_r / R against its bound, per noise point (degrees and pixels)."""
    lines = [
        f"RF single-receiver method: {res['runs']} runs per point, seed {res['seed']}, 270 x 270 px maps",
        f"{'angle deg':>9} {'delay px':>8} {'sigma_r/R':>10} {'bound':>9} {'median':>9} {'IQR':>19} {'kept':>6}",
    ]
    for p in res["points"]:
        iqr = p["iqr_abs"] or [float("nan")] * 2
        lines.append(
            f"{p['angle_sigma_deg']:9.2f} {p['delay_sigma_px']:8.2f} {p['sigma_r_over_R']:10.5f} "
            f"{p['bound']:9.5f} {p['median_abs']:9.5f} [{iqr[0]:8.5f}, {iqr[1]:8.5f}] "
            f"{p['kept'] / p['runs']:6.1%}"
        )
    return "\n".join(lines) + "\n"


def robot_replay_table(trajectory: list[dict[str, Any]], gates: dict[str, Any], events: list[dict[str, Any]]) -> str:
    """About 40 rows of a fused trajectory with its status (m, mm and degrees), the status changes with
    their times and reasons, then the gate counts per source."""
    lines = [
        f"{'t s':>10} {'x m':>10} {'y m':>10} {'yaw deg':>9} {'sd x mm':>8} {'sd y mm':>8} {'sd yaw deg':>10}  status"
    ]
    step = max(1, len(trajectory) // 40)
    for e in trajectory[::step] + ([trajectory[-1]] if trajectory else []):
        c = e["covariance"]
        lines.append(
            f"{e['t']:10.3f} {e['x']:10.4f} {e['y']:10.4f} {math.degrees(e['yaw']):9.2f} "
            f"{1e3 * math.sqrt(c[0][0]):8.1f} {1e3 * math.sqrt(c[1][1]):8.1f} "
            f"{math.degrees(math.sqrt(c[2][2])):10.3f}  {e.get('status', '')}"
        )
    for ev in events:
        t = "start" if ev["t"] is None else f"t = {ev['t']:.3f} s"
        lines.append(f"{t}: {ev['status']} ({ev['reason']})")
    acc = ", ".join(f"{k} {v}" for k, v in sorted(gates["accepted"].items())) or "none"
    rej = ", ".join(f"{k} {v}" for k, v in sorted(gates["rejected"].items())) or "none"
    lines.append(f"accepted: {acc}; rejected by the gates: {rej}")
    return "\n".join(lines) + "\n"
