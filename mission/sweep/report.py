"""A sweep's answer as pictures, from ``DIR/runs.parquet`` and ``DIR/sweep.json`` alone
(``cpf sweep report DIR``; ``cpf sweep`` draws it at the end):

- ``DIR/summary.png``: (a) measured decay rate of ‖θ‖ against measured α̂, every run a dot,
  with Lemma 4's guaranteed rate ((1−α)λ_c − αλ_d)/2 over α (the metrics' decay_rate_guaranteed,
  of ‖x_c‖) and its bound α < λ_c/(λ_c+λ_d) marked; (b) where ``link.delay.fixed_s`` is varied,
  measured decay against the delay, one series per estimator, with the delay certificate's
  rate (``analysis.delay_certificate``, at the sweep's delays, kept in
  ``DIR/delay_certificate.json``) and margin; (c) for the first two varied
  keys with more than one value, the fraction of runs that converged (status ok and
  coordination error over the last 25 % at most CONVERGED_ERROR) per cell, the cells where
  Lemma 4 certifies every run outlined;
- ``DIR/summary.md``: the counts, the Lemma 4 check (runs where α̂ meets the bound and the
  measured decay is below the guarantee: should be none), the table per point;
- ``DIR/delay_sweep.png`` where the delay is varied: coordination error against delay, one
  curve per estimator, diverged runs marked, air times at 80/256/1000 bit/s (docs/delay_sweep.png).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from cpf.errors import ConfigError
from mission.sweep.dataset import read_meta, read_rows
from mission.sweep.runner import VARY_PREFIX

CONVERGED_ERROR = 1e-3      # max |γ_i − γ_j| over the last 25 % of a converged run [-]
DELAY_KEY = "link.delay.fixed_s"
ESTIMATOR_KEY = "coordination.estimator"
MARKED_BIT_RATES_BPS = (80.0, 256.0, 1000.0)
CERTIFICATE_CACHE = "delay_certificate.json"


def converged(row: dict) -> bool:
    e = row.get("coordination_error")
    return row["status"] == "ok" and e is not None and e <= CONVERGED_ERROR


def write_report(out: Path) -> list[Path]:
    """summary.png, summary.md (and delay_sweep.png where the delay is varied) in ``out``."""
    out = Path(out)
    meta = read_meta(out)
    rows = read_rows(out)
    if not rows:
        raise ConfigError(f"{out}: the sweep has no finished runs yet")
    keys = list(meta.get("keys", []))
    panels = _panels(rows, keys)
    paths = [_summary_png(rows, keys, panels, meta, out / "summary.png", out)]
    if DELAY_KEY in keys:
        paths.append(plot_delay_sweep(rows, out / "delay_sweep.png",
                                      title=f"Coordination against delay — {rows[0].get('scenario') or ''}"))
    paths.insert(1, _summary_md(rows, keys, panels, meta, out / "summary.md"))
    return paths


def _value(row: dict, key: str):
    return row.get(VARY_PREFIX + key)


def _map_keys(rows: list[dict], keys: list[str]) -> list[str]:
    """The first two varied keys with more than one value (the convergence map's axes)."""
    many = [k for k in keys if len({json.dumps(_value(r, k)) for r in rows}) > 1]
    return many[:2]


def _panels(rows, keys) -> list[str]:
    panels = ["alpha"]
    if DELAY_KEY in keys:
        panels.append("delay")
    if len(_map_keys(rows, keys)) == 2:
        panels.append("map")
    return panels


def _lemma4_pairs(rows) -> list[tuple[float, float]]:
    return sorted({(r["lambda_c"], r["lambda_d"]) for r in rows
                   if r.get("lambda_c") is not None and r.get("lambda_d") is not None})


def _undelayed(row) -> bool:
    d = _value(row, DELAY_KEY)
    return d is None or float(d) == 0.0


def lemma4_violations(rows) -> list[dict]:
    """Runs where α̂ meets Lemma 4's bound and the measured decay is below its guarantee (runs
    with a varied packet delay above 0 left out: Lemma 4 assumes fresh packets)."""
    return [r for r in rows if r["status"] == "ok" and r.get("lemma4_holds") and _undelayed(r)
            and r.get("decay_rate_per_s") is not None and r.get("decay_rate_guaranteed") is not None
            and r["decay_rate_per_s"] < r["decay_rate_guaranteed"]]


def _summary_png(rows, keys, panels, meta, path: Path, out: Path) -> Path:
    from ground_station.figures import new_figure, save_figure

    fig = new_figure((6.5 * len(panels), 5.0))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, panel in zip(axes, panels):
        if panel == "delay":
            _panel_delay(ax, rows, keys, meta, out)
        else:
            {"alpha": _panel_alpha, "map": _panel_map}[panel](ax, rows, keys, meta)
    fig.suptitle(f"{Path(meta.get('sweep', 'sweep')).name}: {len(rows)} runs of "
                 f"{rows[0].get('scenario') or 'the scenario'}")
    return save_figure(fig, path)


def _panel_alpha(ax, rows, keys, meta) -> None:
    """(a) measured decay against measured α̂, Lemma 4's guarantee and bound."""
    for status, style in (("ok", dict(marker="o", color="C0")), ("diverged", dict(marker="x", color="C3"))):
        pts = [(r["alpha_hat"], r["decay_rate_per_s"]) for r in rows if r["status"] == status
               and r.get("alpha_hat") is not None and r.get("decay_rate_per_s") is not None]
        if pts:
            x, y = np.array(pts).T
            ax.plot(x, y, ls="none", ms=4, alpha=0.6, label=f"{status} runs ({len(pts)})", **style)
    alpha = np.linspace(0.0, 1.0, 201)
    for n, (lc, ld) in enumerate(_lemma4_pairs(rows)[:4]):
        bound = lc / (lc + ld)
        rate = ((1 - alpha) * lc - alpha * ld) / 2
        inside = alpha < bound
        ax.plot(alpha[inside], rate[inside], color=f"C{n + 1}", lw=1.5,
                label=f"Lemma 4: ((1−α)λ_c − αλ_d)/2, λ_c={lc:.3g}, λ_d={ld:.3g}")
        ax.axvline(bound, color=f"C{n + 1}", ls="--", lw=1,
                   label=f"bound α < λ_c/(λ_c+λ_d) = {bound:.3f}")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("measured α̂ (fraction of time not jointly connected, eq. (5))")
    ax.set_ylabel("measured decay rate of ‖θ‖ [1/s]")
    ax.set_title("(a) decay against α̂, Lemma 4")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize="x-small")


def _estimator_of(row) -> str:
    return str(_value(row, ESTIMATOR_KEY) or row.get("estimator") or "")


def delay_curves(meta: dict, estimators, delays, cache: Path | None = None) -> dict:
    """The delay certificate (``analysis.delay_certificate``) of the base scenario's graph,
    gains and rates per estimator at ``delays`` [s]: {estimator: (rates [1/s] per delay,
    margin [s] or None)}, the margin searched up to the largest delay; kept in ``cache`` (a
    JSON file, reused while the question is the same). Empty without the base's numbers."""
    from analysis.delay_certificate import delay_certificate

    base = meta.get("base") or {}
    if not base:
        return {}
    delays = [float(d) for d in delays]
    question = {"base": base, "estimators": sorted(estimators), "delays": delays}
    if cache is not None and cache.exists():
        try:
            kept = json.loads(cache.read_text())
            if kept.get("question") == question:
                return {e: (np.array(r, dtype=float), m) for e, (r, m) in kept["answer"].items()}
        except (OSError, ValueError, KeyError):
            pass
    out = {}
    for est in sorted(estimators):
        certs = [delay_certificate([tuple(e) for e in base["edges"]], base["a1"], base["a2"], est,
                                   d, base["control_hz"], base["v_L"],
                                   margin_search_s=max(delays + [0.0])) for d in delays]
        out[est] = (np.array([c.decay_rate_per_s for c in certs], dtype=float),
                    certs[0].delay_margin_s if certs else None)
    if cache is not None:
        cache.write_text(json.dumps({"question": question, "answer": {
            e: (r.tolist(), m) for e, (r, m) in out.items()}}) + "\n")
    return out


def _panel_delay(ax, rows, keys, meta, out: Path | None = None) -> None:
    """(b) measured decay against the delay, per estimator, with the delay certificate's
    curve and margin."""
    by_est = defaultdict(list)
    for r in rows:
        by_est[_estimator_of(r)].append(r)
    delays = sorted({float(_value(r, DELAY_KEY)) for r in rows})
    curves = delay_curves(meta, [e for e in by_est if e], delays,
                          None if out is None else out / CERTIFICATE_CACHE)
    for n, (est, mine) in enumerate(sorted(by_est.items())):
        ok = [(float(_value(r, DELAY_KEY)), r["decay_rate_per_s"]) for r in mine
              if r["status"] == "ok" and r.get("decay_rate_per_s") is not None]
        bad = [float(_value(r, DELAY_KEY)) for r in mine if r["status"] == "diverged"]
        if ok:
            x, y = np.array(ok).T
            ax.plot(x, y, ls="none", marker="o", ms=4, color=f"C{n}", label=f"{est}: measured")
        if bad:
            ax.plot(bad, [0.0] * len(bad), ls="none", marker="x", ms=8, color=f"C{n}",
                    label=f"{est}: diverged")
        if est in curves:
            rates, margin = curves[est]
            ax.plot(delays, rates, color=f"C{n}", lw=1.2, drawstyle="default",
                    label=f"{est}: delay certificate")
            if margin is not None:
                ax.axvline(margin, color=f"C{n}", ls=":", lw=1.2, label=f"{est}: margin {margin:.2f} s")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("fixed acoustic delay [s]")
    ax.set_ylabel("decay rate of ‖θ‖ [1/s] (< 0: grows)")
    ax.set_title("(b) decay against delay, delay certificate")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize="x-small")


def _axis_values(rows, key):
    values = list(dict.fromkeys(json.dumps(_value(r, key)) for r in rows))
    try:
        return sorted(values, key=lambda v: float(json.loads(v)))
    except (TypeError, ValueError):
        return values


def convergence_map(rows, kx: str, ky: str):
    """Cells of the two keys: x labels, y labels, fraction converged (ny, nx), certified
    (ny, nx: Lemma 4 holds for every run of the cell), runs per cell."""
    xs, ys = _axis_values(rows, kx), _axis_values(rows, ky)
    frac = np.full((len(ys), len(xs)), np.nan)
    cert = np.zeros((len(ys), len(xs)), dtype=bool)
    count = np.zeros((len(ys), len(xs)), dtype=int)
    cells = defaultdict(list)
    for r in rows:
        cells[(json.dumps(_value(r, kx)), json.dumps(_value(r, ky)))].append(r)
    for (x, y), mine in cells.items():
        i, j = ys.index(y), xs.index(x)
        frac[i, j] = np.mean([converged(r) for r in mine])
        cert[i, j] = all(r.get("lemma4_holds") and _undelayed(r) for r in mine)
        count[i, j] = len(mine)
    return xs, ys, frac, cert, count


def _panel_map(ax, rows, keys, meta) -> None:
    """(c) fraction converged over two varied keys, Lemma 4's certified cells outlined."""
    from matplotlib.patches import Rectangle

    kx, ky = _map_keys(rows, keys)
    xs, ys, frac, cert, _ = convergence_map(rows, kx, ky)
    im = ax.imshow(frac, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="viridis")
    for i in range(len(ys)):
        for j in range(len(xs)):
            if cert[i, j]:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//",
                                       edgecolor="white", lw=1.0))
    label = lambda v: f"{json.loads(v):.3g}" if isinstance(json.loads(v), float) else str(json.loads(v))  # noqa: E731
    step_x = max(1, len(xs) // 10)
    ax.set_xticks(range(0, len(xs), step_x), [label(v) for v in xs[::step_x]], fontsize="small",
                  rotation=20, ha="right")
    ax.set_yticks(range(len(ys)), [label(v) for v in ys], fontsize="small")
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    ax.set_title(f"(c) fraction converged (coordination error ≤ {CONVERGED_ERROR:g});\n"
                 f"hatched: Lemma 4 certifies every run (α̂ < bound, no delay)", fontsize="medium")
    ax.figure.colorbar(im, ax=ax, label="fraction of runs converged")


def _fmt(x, f=".3g") -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, f)


def _summary_md(rows, keys, panels, meta, path: Path) -> Path:
    n = len(rows)
    count = lambda s: sum(r["status"] == s for r in rows)  # noqa: E731
    lines = [f"# Sweep {Path(meta.get('sweep', '')).name}", "",
             f"Scenario `{meta.get('scenario')}`; varied: {', '.join(f'`{k}`' for k in keys)}; "
             f"{meta.get('points')} points × {meta.get('seeds')} seeds = {meta.get('runs')} runs.", "",
             f"- runs in the dataset: {n} of {meta.get('runs')} ({count('ok')} ok, "
             f"{count('diverged')} diverged, {count('error')} failed)",
             f"- converged (ok and coordination error over the last 25 % ≤ {CONVERGED_ERROR:g}): "
             f"{sum(converged(r) for r in rows)}"]
    for lc, ld in _lemma4_pairs(rows):
        lines.append(f"- Lemma 4 (λ_c = {lc:.4g} 1/s, λ_d = {ld:.4g} 1/s): bound α < "
                     f"{lc / (lc + ld):.4f}; guaranteed decay of ‖x_c‖ ((1−α)λ_c − αλ_d)/2")
    holds = [r for r in rows if r["status"] == "ok" and r.get("lemma4_holds") and _undelayed(r)]
    bad = lemma4_violations(rows)
    lines.append(f"- runs where α̂ meets the bound: {len(holds)}; of them measured decay below "
                 f"the guarantee: {len(bad)}"
                 + (" (runs with a packet delay left out: Lemma 4 assumes fresh packets)"
                    if DELAY_KEY in keys else "") + (" (runs " + ", ".join(str(r["run"]) for r in bad[:20]) + ")" if bad else ""))
    cache = path.parent / CERTIFICATE_CACHE
    if DELAY_KEY in keys and cache.exists():
        kept = json.loads(cache.read_text())
        top = max(kept["question"]["delays"] + [0.0])
        for est, (_, margin) in sorted(kept["answer"].items()):
            lines.append(f"- delay certificate, {est}: " + (
                f"delay margin {margin:.2f} s" if margin is not None
                else f"no delay margin up to {top:g} s"))
    errors = [r for r in rows if r["status"] == "error"]
    for r in errors[:10]:
        lines.append(f"- run {r['run']} failed: {r['error']}")
    lines += ["", "Panels in summary.png: " + ", ".join(
        {"alpha": "(a) decay against α̂ with Lemma 4", "delay": "(b) decay against delay",
         "map": "(c) fraction converged over two keys"}[p] for p in panels), "",
        "| " + " | ".join(keys) + " | runs | ok | diverged | failed | mean α̂ | mean decay [1/s] | "
        "guaranteed [1/s] | converged |",
        "|" + "---|" * (len(keys) + 8)]
    points = defaultdict(list)
    for r in rows:
        points[r["point"]].append(r)
    for p in sorted(points)[:500]:
        mine = points[p]
        a = [r["alpha_hat"] for r in mine if r.get("alpha_hat") is not None]
        d = [r["decay_rate_per_s"] for r in mine if r.get("decay_rate_per_s") is not None]
        g = [r["decay_rate_guaranteed"] for r in mine if r.get("decay_rate_guaranteed") is not None]
        cells = [str(_value(mine[0], k)) for k in keys]
        lines.append("| " + " | ".join(cells + [
            str(len(mine)), str(sum(r["status"] == "ok" for r in mine)),
            str(sum(r["status"] == "diverged" for r in mine)),
            str(sum(r["status"] == "error" for r in mine)),
            _fmt(float(np.mean(a)) if a else None), _fmt(float(np.mean(d)) if d else None),
            _fmt(float(np.mean(g)) if g else None), f"{sum(converged(r) for r in mine)}/{len(mine)}"]) + " |")
    path.write_text("\n".join(lines) + "\n")
    return path


def plot_delay_sweep(rows: list[dict], path: Path, title: str) -> Path:
    """``delay_sweep_figure`` written to ``path``."""
    from ground_station.figures import save_figure

    return save_figure(delay_sweep_figure(rows, title), path)


def delay_sweep_figure(rows: list[dict], title: str):
    """Coordination error (log) against delay, one curve per estimator (mean over seeds),
    diverged runs marked at the top, the packet's air time at 80, 256, 1000 bit/s marked; the
    legend beside the axes, so that it hides no air-time label (issue 25 item 9)."""
    from cpf.wire import PACKET_SIZE
    from ground_station.figures import new_figure

    fig = new_figure((9.5, 5.0))
    fig.set_layout_engine("constrained")
    ax = fig.subplots()
    finite = [r["coordination_error"] for r in rows
              if r.get("coordination_error") and r["status"] == "ok"]
    top = max(finite + [1.0]) * 10
    floor = 1e-15
    by_est = defaultdict(list)
    for r in rows:
        by_est[_estimator_of(r)].append(r)
    for n, (est, mine) in enumerate(by_est.items()):
        ok = defaultdict(list)
        for r in mine:
            if r["status"] == "ok" and r.get("coordination_error") is not None:
                ok[float(_value(r, DELAY_KEY))].append(r["coordination_error"])
        bad = sorted({float(_value(r, DELAY_KEY)) for r in mine if r["status"] == "diverged"})
        xs = sorted(ok)
        ax.plot(xs, [max(float(np.mean(ok[x])), floor) for x in xs], marker="o", ms=4,
                color=f"C{n}", label=est)
        if bad:
            ax.plot(bad, [top] * len(bad), ls="none", marker="x", ms=8, color=f"C{n}",
                    label=f"{est}: diverged")
    for bps in MARKED_BIT_RATES_BPS:
        air = 8.0 * PACKET_SIZE / bps
        ax.axvline(air, color="0.5", ls="--", lw=0.8)
        ax.text(air, 0.02, f" air time at {bps:g} bit/s", rotation=90, fontsize="small",
                color="0.35", transform=ax.get_xaxis_transform(), va="bottom")
    ax.set_yscale("log")
    ax.set_xlabel("fixed acoustic delay [s]")
    ax.set_ylabel("coordination error, last 25 % (max |γ_i − γ_j|) [-]")
    ax.set_title(title)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig
