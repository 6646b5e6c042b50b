"""Underwater acoustics of a modem link: does a packet of ``bits`` bits sent over ``d_m`` survive?

Pure functions over numpy (scalars or arrays), units in the names::

    thorp_absorption_db_km(f_khz)       Thorp's absorption a(f) [dB/km], f in kHz
    transmission_loss_db(d_m, f_khz, k) k 10 log10(d) + d/1000 a(f)  [dB re 1 m]
    noise_psd_db(f_khz, wind_m_s, s)    Stojanovic's ambient noise: turbulence + shipping + wind
                                        + thermal [dB re uPa^2/Hz] (ns-3 UanNoiseModelDefault)
    noise_db(f_khz, bandwidth_hz, ...)  the noise over the band: psd + 10 log10(B) [dB re uPa^2]
    snr_db(d_m, ChannelParams)          SL - TL - noise over the band [dB]
    ber(snr_db, modulation)             bpsk: 0.5 erfc(sqrt(snr)), bfsk: 0.5 exp(-snr/2)
                                        (DESERT Underwater's physical layer)
    per(ber, bits)                      1 - (1 - BER)^bits
    packet_error_rate(d_m, bits, p)     all of it; 1 beyond ``max_range_m``

References: M. Stojanovic, "On the relationship between capacity and distance in an underwater
acoustic communication channel", WUWNet 2006 (eqs. for a(f) and the four noise spectra);
ns-3 ``UanNoiseModelDefault`` and ``UanPropModelThorp``; DESERT ``uwphysical``.

``ChannelParams`` defaults describe a WHOI Micro-Modem class link (25 kHz carrier, 5 kHz band,
FH-FSK at 80 bit/s, ~185 dB re uPa @ 1 m; Freitag et al., OCEANS 2005); see the README.

netem's ``netem.channel.PhysicalChannels`` draws the packet fates from these (seeded per edge);
the ground station's link budget and report plot them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpf.errors import ConfigError

MODULATIONS = ("bpsk", "bfsk")


def thorp_absorption_db_km(f_khz):
    """Thorp's absorption coefficient a(f) [dB/km], f [kHz] (valid above a few hundred Hz)."""
    f2 = np.square(np.asarray(f_khz, dtype=float))
    return 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003


def transmission_loss_db(d_m, f_khz, spreading_k=1.5):
    """Transmission loss [dB re 1 m]: k 10 log10(d/1 m) + d/1000 a(f); d [m] (>= 1 m used)."""
    d_m = np.maximum(np.asarray(d_m, dtype=float), 1.0)
    return spreading_k * 10.0 * np.log10(d_m) + d_m / 1000.0 * thorp_absorption_db_km(f_khz)


def noise_psd_db(f_khz, wind_m_s=1.0, shipping=0.0):
    """Ambient noise power spectral density [dB re uPa^2/Hz], Stojanovic / ns-3 default model:
    the sum (in power) of turbulence, shipping (activity 0..1), wind [m/s] and thermal noise."""
    f = np.asarray(f_khz, dtype=float)
    lf = np.log10(f)
    turbulence = 17.0 - 30.0 * lf
    ships = 40.0 + 20.0 * (shipping - 0.5) + 26.0 * lf - 60.0 * np.log10(f + 0.03)
    wind = 50.0 + 7.5 * math.sqrt(wind_m_s) + 20.0 * lf - 40.0 * np.log10(f + 0.4)
    thermal = -15.0 + 20.0 * lf
    power = sum(10.0 ** (x / 10.0) for x in (turbulence, ships, wind, thermal))
    return 10.0 * np.log10(power)


def noise_db(f_khz, bandwidth_hz, wind_m_s=1.0, shipping=0.0):
    """Noise power over the band [dB re uPa^2]: the PSD at the centre frequency + 10 log10(B)."""
    return noise_psd_db(f_khz, wind_m_s, shipping) + 10.0 * np.log10(bandwidth_hz)


def ber(snr_db, modulation: str):
    """Bit error rate at ``snr_db`` [dB]: bpsk 0.5 erfc(sqrt(snr)), bfsk 0.5 exp(-snr/2)."""
    snr = 10.0 ** (np.asarray(snr_db, dtype=float) / 10.0)
    if modulation == "bpsk":
        from scipy.special import erfc       # only for a BPSK channel model: a lazy import

        return 0.5 * erfc(np.sqrt(snr))
    if modulation == "bfsk":
        return 0.5 * np.exp(-snr / 2.0)
    raise ConfigError(f"modulation = {modulation!r}: must be one of {list(MODULATIONS)}")


def per(ber_, bits):
    """Packet error rate of a ``bits``-bit packet with independent bit errors."""
    return 1.0 - np.power(1.0 - np.asarray(ber_, dtype=float), bits)


@dataclass(frozen=True)
class ChannelParams:
    """The modem and the sea (the scenario's ``link.channel``); defaults: a WHOI Micro-Modem
    class link at 25 kHz in a calm sea (ns-3's default wind and shipping)."""

    frequency_khz: float = 25.0          # carrier [kHz]
    bandwidth_hz: float = 5000.0         # receiver band [Hz]
    source_level_db: float = 185.0       # [dB re uPa @ 1 m]
    spreading: float = 1.5               # k: 1 cylindrical, 2 spherical, 1.5 practical
    wind_m_s: float = 1.0                # surface wind [m/s]
    shipping: float = 0.0                # shipping activity [0, 1]
    modulation: str = "bfsk"             # bpsk | bfsk
    bit_rate_bps: float = 80.0           # [bit/s]; also sets the air time
    max_range_m: float | None = None     # hard cut beyond this range [m]

    def __post_init__(self) -> None:
        for name in ("frequency_khz", "bandwidth_hz", "bit_rate_bps"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name} = {value!r}: must be > 0")
        if not 0.0 <= self.shipping <= 1.0:
            raise ConfigError(f"shipping = {self.shipping!r}: must be in [0, 1]")
        if not (math.isfinite(self.wind_m_s) and self.wind_m_s >= 0.0):
            raise ConfigError(f"wind_m_s = {self.wind_m_s!r}: must be >= 0")
        if self.modulation not in MODULATIONS:
            raise ConfigError(f"modulation = {self.modulation!r}: must be one of {list(MODULATIONS)}")
        if self.max_range_m is not None and not self.max_range_m > 0.0:
            raise ConfigError(f"max_range_m = {self.max_range_m!r}: must be > 0")

    @property
    def noise_db(self) -> float:
        """Noise over the band [dB re uPa^2]."""
        return float(noise_db(self.frequency_khz, self.bandwidth_hz, self.wind_m_s, self.shipping))

    def describe(self) -> str:
        rng = f", max range {self.max_range_m:g} m" if self.max_range_m else ""
        return (f"channel: {self.modulation} {self.bit_rate_bps:g} bit/s at {self.frequency_khz:g} kHz"
                f" ({self.bandwidth_hz:g} Hz band), SL {self.source_level_db:g} dB, k {self.spreading:g},"
                f" wind {self.wind_m_s:g} m/s, shipping {self.shipping:g}{rng}")


def snr_db(d_m, p: ChannelParams):
    """Signal-to-noise ratio over the band at range d [m] [dB]."""
    return p.source_level_db - transmission_loss_db(d_m, p.frequency_khz, p.spreading) - p.noise_db


def packet_error_rate(d_m, bits, p: ChannelParams):
    """Probability that a ``bits``-bit packet sent over d [m] is lost (1 beyond max_range_m)."""
    d_m = np.asarray(d_m, dtype=float)
    out = per(ber(snr_db(d_m, p), p.modulation), bits)
    if p.max_range_m is not None:
        out = np.where(d_m > p.max_range_m, 1.0, out)
    return out


def range_at_per_m(target_per: float, bits: int, p: ChannelParams,
                   lo_m: float = 1.0, hi_m: float = 1e6) -> float | None:
    """The range [m] at which the PER (monotone in range) crosses ``target_per`` (bisection,
    ignoring max_range_m); None if it does not cross within [lo_m, hi_m]."""
    params = ChannelParams(**{**p.__dict__, "max_range_m": None})
    f = lambda d: float(packet_error_rate(d, bits, params)) - target_per  # noqa: E731
    if f(lo_m) > 0 or f(hi_m) < 0:
        return None
    for _ in range(200):
        mid = math.sqrt(lo_m * hi_m)
        lo_m, hi_m = (mid, hi_m) if f(mid) < 0 else (lo_m, mid)
        if hi_m / lo_m < 1 + 1e-12:
            break
    return 0.5 * (lo_m + hi_m)


