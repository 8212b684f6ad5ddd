"""Sensor noise on the measured posture, as a pure function of (seed, channel, time).

Independent standard normal values at knots ``k * period`` (SplitMix64 bits, Box-Muller), linear in
between: continuous in ``t`` (a switching function built on a noisy measurement can be bracketed by
an event locator) and the same on every evaluation at the same time, so a rolled-back step or a
restored FMU state replays it exactly. Scalar, on :mod:`math` alone (the controller FMU's law
needs no numpy). Used by the controller FMU's ``noise_std``/``noise_seed``/``noise_period``.
"""
from __future__ import annotations

import math

__all__ = ["unit_normal", "sensor_noise"]

_MASK = 0xFFFFFFFFFFFFFFFF


def unit_normal(seed: int, channel: int, k: int) -> float:
    """A standard normal value that is a pure function of ``(seed, channel, k)`` (SplitMix64, Box-Muller)."""
    z = (seed * 0x9E3779B97F4A7C15 + channel * 0xD1B54A32D192ED03 + k * 0x94D049BB133111EB) & _MASK
    out = []
    for _ in range(2):
        z = (z + 0x9E3779B97F4A7C15) & _MASK
        x = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
        out.append(((x ^ (x >> 31)) >> 11) * 2.0**-53)
    return math.sqrt(-2.0 * math.log(1.0 - out[0])) * math.cos(2.0 * math.pi * out[1])


def sensor_noise(std: float, seed: int, period: float, t: float, channel: int) -> float:
    """The noise on one measured angle (``channel``: 0 psi, 1 theta) at time ``t``: knots every
    ``period`` with independent N(0, std^2) values, linear in between."""
    s = t / period
    k = math.floor(s)
    f = s - k
    seed = int(seed)
    a, b = unit_normal(seed, channel, k), unit_normal(seed, channel, k + 1)
    return std * ((1.0 - f) * a + f * b)
