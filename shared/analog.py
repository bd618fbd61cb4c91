"""Analog-voltage samples: what a DAQ or serial ADC delivers (the optical strain sensor's
photodiodes), shared by the slave's drivers and the simulated bench."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AnalogSample:
    """One acquisition of an analog-voltage source."""

    volts: tuple[float, ...]
    """One voltage per channel, in the source's ``channels`` order, V."""
    stamp: float
    """When the sample was taken, s (the consumer's clock)."""


__all__ = ["AnalogSample"]
