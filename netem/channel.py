"""The physical channel of each directed edge in netem: the fate of every packet offered to it,
from the distance at send time and the models of ``cpf.acoustics`` (Thorp absorption,
spreading, Stojanovic noise, BPSK/BFSK bit errors, packet error rate, optional hard range).

Randomness: one ``PhysicalChannel`` per directed edge with its own generator
``SeedSequence([seed, src, dst, CHANNEL_STREAM])``, independent of the link model's (so a packet
must survive both, and adding the channel does not change the model's outcomes); one uniform is
drawn per packet offered to it, whatever the outcome. Same seed, same packets: same fates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cpf.acoustics import ChannelParams, ber, per, snr_db

#: Distinguishes the physical channel's generator from the link model's on the same edge.
CHANNEL_STREAM = 1


@dataclass
class PhysicalChannel:
    """The physical channel of directed edge src -> dst: one uniform per packet offered."""

    params: ChannelParams
    rng: np.random.Generator
    n_sent: int = 0
    lost: dict = field(default_factory=lambda: {"range": 0, "snr": 0})

    def transmit(self, distance_m: float, bits: int) -> tuple[bool, str, float]:
        """(delivered, reason if lost ('range' or 'snr'), SNR [dB]) of one packet."""
        u = float(self.rng.random())
        self.n_sent += 1
        snr = float(snr_db(distance_m, self.params))
        if self.params.max_range_m is not None and distance_m > self.params.max_range_m:
            self.lost["range"] += 1
            return False, "range", snr
        if u < float(per(ber(snr, self.params.modulation), bits)):
            self.lost["snr"] += 1
            return False, "snr", snr
        return True, "", snr


def channel_rng(seed: int, src: int, dst: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(src), int(dst), CHANNEL_STREAM]))


def make_physical_channel(params: ChannelParams, seed: int, src: int, dst: int) -> PhysicalChannel:
    return PhysicalChannel(params, channel_rng(seed, src, dst))
