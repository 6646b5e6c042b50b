"""The physical channel of each directed edge in netem: the fate of every packet offered to it,
from the distance at send time and the models of ``cpf.acoustics`` (Thorp absorption,
spreading, Stojanovic noise, BPSK/BFSK bit errors, packet error rate, optional hard range).

Randomness: each directed edge has its own generator ``SeedSequence([seed, src, dst,
CHANNEL_STREAM])``, independent of the link model's (so a packet must survive both, and adding
the channel does not change the model's outcomes); one uniform is drawn per packet offered to
it, whatever the outcome. Same seed, same packets: same fates. ``PhysicalChannels`` decides the
packets of many edges at once (numpy over the edges; the generators read ahead in blocks give
the numbers a draw per packet would).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from cpf.acoustics import ChannelParams, ber, per, snr_db
from netem.links import EdgeUniforms

#: Distinguishes the physical channel's generator from the link model's on the same edge.
CHANNEL_STREAM = 1


class ChannelFates(NamedTuple):
    """Per packet offered: lost beyond ``max_range_m``, lost to bit errors, and its SNR [dB]."""

    out_of_range: np.ndarray
    bit_errors: np.ndarray
    snr_db: np.ndarray


class PhysicalChannels:
    """The physical channel of directed edges src[e] -> dst[e]: one uniform per packet offered."""

    def __init__(self, params: ChannelParams, seed: int, src: Sequence[int], dst: Sequence[int]) -> None:
        self.params = params
        self.uniforms = EdgeUniforms(seed, src, dst, CHANNEL_STREAM)

    def transmit(self, rows: np.ndarray, distance_m: np.ndarray, bits: np.ndarray) -> ChannelFates:
        """The fates of one packet of ``bits`` [bit] offered on each edge listed (distinct
        rows) over ``distance_m`` [m]."""
        u = self.uniforms.take(rows)
        snr = snr_db(distance_m, self.params)
        if self.params.max_range_m is None:
            out_of_range = np.zeros(len(rows), dtype=bool)
        else:
            out_of_range = distance_m > self.params.max_range_m
        bit_errors = ~out_of_range & (u < per(ber(snr, self.params.modulation), bits))
        return ChannelFates(out_of_range, bit_errors, snr)
