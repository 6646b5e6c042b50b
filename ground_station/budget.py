"""``cpf channel SCENARIO --out DIR``: the link budget of a scenario's physical channel.

Against range, for the scenario's ``link.channel`` (its defaults if it has none), the packet's
size and bit rate: transmission loss, noise over the band, SNR and packet error rate, with the
ranges where the PER crosses 10 % and 90 % marked. Writes ``DIR/link_budget.csv`` (the table),
``DIR/link_budget.json`` (parameters and the two ranges) and ``DIR/link_budget.png``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cpf.errors import ConfigError
from cpf.scenario import load_scenario
from cpf.wire import PACKET_SIZE
from cpf import acoustics as ch


@dataclass(frozen=True)
class LinkBudget:
    params: ch.ChannelParams
    bits: int
    air_time_s: float
    range_m: np.ndarray
    tl_db: np.ndarray
    noise_db: float
    snr_db: np.ndarray
    per: np.ndarray
    per10_range_m: float | None
    per90_range_m: float | None


def link_budget(params: ch.ChannelParams, bits: int = 8 * PACKET_SIZE, n: int = 400) -> LinkBudget:
    """The budget on a log grid of ranges from 10 m to beyond the 90 % PER range."""
    r10 = ch.range_at_per_m(0.1, bits, params)
    r90 = ch.range_at_per_m(0.9, bits, params)
    far = max(r90 or 1e4, params.max_range_m or 0.0) * 1.5
    d = np.geomspace(10.0, far, n)
    return LinkBudget(params, bits, bits / params.bit_rate_bps, d,
                      ch.transmission_loss_db(d, params.frequency_khz, params.spreading),
                      params.noise_db, ch.snr_db(d, params), ch.packet_error_rate(d, bits, params),
                      r10, r90)


def write_budget(b: LinkBudget, out: Path) -> list[Path]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create ({exc.strerror})") from None
    table, meta, fig_path = out / "link_budget.csv", out / "link_budget.json", out / "link_budget.png"
    with open(table, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["range_m", "transmission_loss_db", "noise_db", "snr_db", "per"])
        for row in zip(b.range_m, b.tl_db, np.full_like(b.range_m, b.noise_db), b.snr_db, b.per):
            w.writerow([f"{v:.6g}" for v in row])
    meta.write_text(json.dumps({"channel": asdict(b.params), "bits": b.bits,
                                "air_time_s": b.air_time_s, "noise_db": b.noise_db,
                                "per10_range_m": b.per10_range_m, "per90_range_m": b.per90_range_m},
                               indent=2))
    fig = Figure(figsize=(8, 7))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.semilogx(b.range_m, b.tl_db, label="transmission loss [dB]")
    ax1.semilogx(b.range_m, np.full_like(b.range_m, b.noise_db), label="noise over the band [dB re µPa²]")
    ax1.semilogx(b.range_m, b.snr_db, label="SNR [dB]")
    ax1.axhline(0.0, color="0.7", lw=0.8)
    ax1.set_ylabel("dB")
    ax1.legend(loc="best", fontsize=8)
    p = b.params
    ax1.set_title(f"{p.modulation.upper()} {p.bit_rate_bps:g} bit/s, {p.frequency_khz:g} kHz, "
                  f"{p.bandwidth_hz:g} Hz, SL {p.source_level_db:g} dB, k {p.spreading:g}, "
                  f"wind {p.wind_m_s:g} m/s, shipping {p.shipping:g}; {b.bits}-bit packet", fontsize=9)
    ax2.semilogx(b.range_m, b.per, color="k", label="packet error rate")
    for r, lbl, c, y, dx, ha in ((b.per10_range_m, "PER 10 %", "tab:green", 0.25, -4, "right"),
                                 (b.per90_range_m, "PER 90 %", "tab:red", 0.75, 4, "left")):
        if r is not None:
            for ax in (ax1, ax2):
                ax.axvline(r, color=c, ls="--", lw=1)
            ax2.annotate(f"{lbl}: {r:.0f} m", (r, y), fontsize=8, color=c, ha=ha,
                         xytext=(dx, 0), textcoords="offset points")
    if p.max_range_m:
        ax2.axvline(p.max_range_m, color="0.4", ls=":", lw=1, label="max_range_m")
    ax2.set_xlabel("range [m]")
    ax2.set_ylabel("PER")
    ax2.set_ylim(-0.02, 1.02)
    ax2.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(fig_path, dpi=110)
    return [table, meta, fig_path]


def channel_main(scenario_path: str | Path, out: str | Path) -> tuple[LinkBudget, list[Path], bool]:
    """Budget of the scenario's channel; the bool says whether it had one (else the defaults)."""
    sc = load_scenario(scenario_path)
    has = sc.link.channel is not None
    params = ch.ChannelParams(**sc.link.channel.model_dump()) if has else ch.ChannelParams()
    b = link_budget(params)
    return b, write_budget(b, Path(out)), has
