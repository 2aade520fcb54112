"""The distance-based LoS Shannon channel of the paper (Eq. capacity) and its delay model."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import _validate as v
from ._errors import ScenarioError

__all__ = ["ChannelModel", "MIN_MODEL_DISTANCE_M"]

# The far-field model diverges at d -> 0. Distances are floored here so that capacities
# stay finite (two coincident nodes break the separation constraint anyway).
MIN_MODEL_DISTANCE_M = 1e-3

# Noise over 10 MHz: thermal -174 dBm/Hz + 70 dB + a 4 dB noise figure = -100 dBm.
_PAPER_NOISE_W = 1e-13
_PAPER_R_MAX_M = 13.5


@dataclass(frozen=True)
class ChannelModel:
    """Hop capacity ``c(d) = B log2(1 + P_t / ((N0 + I) d^alpha))`` for a LoS hop, 0 if blocked.

    ``tx_power_w`` is the power received at the 1 m reference distance: the model of the
    paper has no separate reference loss, so antenna gains and the 1-m path loss are folded
    into it. Units: Hz, W, bit/s, bit, s.
    """

    bandwidth_hz: float
    pathloss_exponent: float
    tx_power_w: float
    noise_w: float
    interference_w: float
    min_rate_bps: float
    packet_bits: float
    proc_delay_s: float
    eps_c_bps: float

    def __post_init__(self) -> None:
        checks = {
            "bandwidth_hz": v.positive,
            "pathloss_exponent": v.positive,
            "tx_power_w": v.positive,
            "noise_w": v.non_negative,
            "interference_w": v.non_negative,
            "min_rate_bps": v.non_negative,
            "packet_bits": v.positive,
            "proc_delay_s": v.non_negative,
            "eps_c_bps": v.positive,
        }
        for name, check in checks.items():
            object.__setattr__(self, name, check(getattr(self, name), name))
        if self.noise_w + self.interference_w <= 0.0:
            raise ScenarioError("noise_w", self.noise_w, "noise plus interference must be > 0")

    @classmethod
    def paper(cls, r_max_m: float = _PAPER_R_MAX_M) -> "ChannelModel":
        """The paper's channel: 10 MHz, alpha 2.1, 2 Mbit/s minimum rate, 1 Mbit packets,
        2 ms per hop; the transmit power is chosen so that the minimum rate falls exactly at
        ``r_max_m`` (SNR about 35 at 1 m for the default 13.5 m)."""
        r_max_m = v.positive(r_max_m, "r_max_m")
        bandwidth, alpha, c_min = 10e6, 2.1, 2e6
        snr_1m = (2.0 ** (c_min / bandwidth) - 1.0) * r_max_m**alpha
        return cls(
            bandwidth_hz=bandwidth,
            pathloss_exponent=alpha,
            tx_power_w=snr_1m * _PAPER_NOISE_W,
            noise_w=_PAPER_NOISE_W,
            interference_w=0.0,
            min_rate_bps=c_min,
            packet_bits=1e6,
            proc_delay_s=2e-3,
            eps_c_bps=1e3,
        )

    @property
    def snr_at_1m(self) -> float:
        return self.tx_power_w / (self.noise_w + self.interference_w)

    def capacity_bps(self, distance_m, los=True) -> np.ndarray:
        """Capacity of hops of the given lengths (any shape, metres); 0 where ``los`` is False."""
        d = np.maximum(np.asarray(distance_m, dtype=float), MIN_MODEL_DISTANCE_M)
        c = self.bandwidth_hz * np.log2(1.0 + self.snr_at_1m / d**self.pathloss_exponent)
        return np.where(los, c, 0.0)

    def clipped_capacity_bps(self, capacity_bps) -> np.ndarray:
        return np.maximum(np.asarray(capacity_bps, dtype=float), self.eps_c_bps)

    def end_to_end_delay_s(self, capacity_bps, axis: int = -1) -> np.ndarray:
        """``sum_i L / max(c_i, eps_c) + (hops) tau`` along ``axis`` (the hops)."""
        c = np.asarray(capacity_bps, dtype=float)
        hops = c.shape[axis]
        return np.sum(self.packet_bits / self.clipped_capacity_bps(c), axis=axis) + hops * self.proc_delay_s

    def range_for_rate_m(self, rate_bps: float) -> float:
        """The hop length at which the capacity equals ``rate_bps`` (inverse of the model)."""
        rate_bps = v.positive(rate_bps, "rate_bps")
        snr_needed = 2.0 ** (rate_bps / self.bandwidth_hz) - 1.0
        return float((self.snr_at_1m / snr_needed) ** (1.0 / self.pathloss_exponent))

    def to_json(self) -> dict:
        return asdict(self)
