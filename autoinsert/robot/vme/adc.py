"""The Data Translation 16-channel differential ADC on the A16 space, and what its channels carry.

Thesis 2.2.1: the processor writes the starting and ending channels to a
register of the ADC, writes another register to begin the conversion, then
polls the board, reading each channel as it is sampled. Channels (1-based):

- 1..6: the AMTI base sensor amplifier (Fx Fy Fz Mx My Mz volts);
- 7, 8: tied to ground (floating channels would induce noise on their neighbours);
- 9..16: the JR3 wrist bridges through connector J4 (Appendix B.5), in
  :data:`~autoinsert.robot.interface.BRIDGE_NAMES` order ``Ah Av Bh Bv Ch Cv Dh Dv``.

Register map (:class:`AdcLayout`, byte offsets from ``base``):

===========  ==============================================================
``0x00``     status (read): bit 15 ``BUSY``, bit 14 ``DONE``, bits 7..0 the
             number of channels of the current scan converted so far
``0x02``     scan range (write): end channel << 8 | start channel
``0x04``     start conversion (write any value)
``0x06``     digital output (write): bit 0 energizes the hydraulic solenoid relay
``0x20 + 2 (c - 1)``  data of channel ``c``: 16-bit two's complement, +-10 V
===========  ==============================================================

The solenoid relay sits on this board rather than on the PMAC so that the
hydraulics can still be cut when the PMAC's PLCs have stopped.

Scaling: ADC counts to volts at 10 V / 32768 per count. The base sensor
volts become the base wrench through :class:`BaseSensorCalibration`
(``W = C (v - v0)``, a documented 6x6 matrix; the default is *chosen*, the
thesis gives no figures). Wrist bridges stay volts (the controller's wrist
calibration, eq. 2-2 to 2-4, takes them from there).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .link import READ, WRITE, AddressSpace, Op, Status, VmeError, VmeLink, transact

__all__ = [
    "ADC_BUSY",
    "ADC_DONE",
    "ADC_FULL_SCALE_V",
    "BASE_CHANNELS",
    "GROUND_CHANNELS",
    "BRIDGE_CHANNELS",
    "DOUT_SOLENOID",
    "AdcLayout",
    "AdcTimeout",
    "BaseSensorCalibration",
    "DtAdc",
    "counts_to_volts",
    "volts_to_counts",
]

ADC_BUSY = 0x8000
ADC_DONE = 0x4000
ADC_FULL_SCALE_V = 10.0
BASE_CHANNELS = (1, 2, 3, 4, 5, 6)
GROUND_CHANNELS = (7, 8)
BRIDGE_CHANNELS = (9, 10, 11, 12, 13, 14, 15, 16)
DOUT_SOLENOID = 0x0001


def counts_to_volts(word: int | np.ndarray) -> float | np.ndarray:
    """ADC data word(s) (16-bit two's complement) to volts."""
    w = np.asarray(word, dtype=np.int64)
    v = np.where(w & 0x8000, w - 0x10000, w) * (ADC_FULL_SCALE_V / 32768.0)
    return float(v) if v.ndim == 0 else v


def volts_to_counts(volts: float | np.ndarray) -> int | np.ndarray:
    """Volts to ADC data word(s), saturating at the converter's range (the emulator's side)."""
    c = np.clip(np.round(np.asarray(volts, dtype=float) * (32768.0 / ADC_FULL_SCALE_V)), -32768, 32767).astype(np.int64) & 0xFFFF
    return int(c) if c.ndim == 0 else c


@dataclass(frozen=True)
class AdcLayout:
    """Register addresses of the Data Translation board (A16)."""

    base: int = 0x1000
    status_offset: int = 0x00
    scan_offset: int = 0x02
    start_offset: int = 0x04
    dout_offset: int = 0x06
    data_offset: int = 0x20
    channels: int = 16

    def __post_init__(self) -> None:
        end = self.base + self.data_offset + 2 * self.channels
        if self.base % 2 or self.base < 0 or end > AddressSpace.A16.size:
            raise ValueError(f"AdcLayout.base: 0x{self.base:X} puts the board outside the A16 space or on an odd address")
        if not 1 <= self.channels <= 64:
            raise ValueError(f"AdcLayout.channels: expected 1..64, got {self.channels!r}")

    @property
    def status_addr(self) -> int:
        return self.base + self.status_offset

    @property
    def scan_addr(self) -> int:
        return self.base + self.scan_offset

    @property
    def start_addr(self) -> int:
        return self.base + self.start_offset

    @property
    def dout_addr(self) -> int:
        return self.base + self.dout_offset

    def data_addr(self, channel: int) -> int:
        if not 1 <= channel <= self.channels:
            raise ValueError(f"ADC channel {channel} is not one of 1..{self.channels}")
        return self.base + self.data_offset + 2 * (channel - 1)


class AdcTimeout(VmeError):
    """The scan did not finish within the bounded number of status polls."""


@dataclass(frozen=True)
class BaseSensorCalibration:
    """The AMTI base sensor amplifier: ``wrench = matrix @ (volts - zero_v)`` [N, Nm] from channels 1..6.

    The wrench is the one the arm exerts on its base (base axes, moments about
    the base origin), as :class:`~autoinsert.robot.interface.RobotState` defines it.
    Default (*chosen*: the thesis gives no figures): +-10 V full scale of
    4450 N on Fx and Fy, 8900 N on Fz, 2825 Nm on Mx and My, 1410 Nm on Mz, no
    cross-talk. The arm alone loads it with about 1140 N and 800 Nm, so it
    stays within range with margin; one count is 0.14 N / 0.09 Nm, under the
    sensor noise. Replace with the amplifier's calibration sheet on the real arm.
    """

    matrix: tuple[tuple[float, ...], ...] = tuple(
        tuple(float(v) if i == j else 0.0 for j in range(6))
        for i, v in enumerate((445.0, 445.0, 890.0, 282.5, 282.5, 141.0))
    )
    zero_v: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        C = np.asarray(self.matrix, dtype=float)
        if C.shape != (6, 6) or not np.all(np.isfinite(C)) or abs(np.linalg.det(C)) < 1e-9:
            raise ValueError("BaseSensorCalibration.matrix: expected a finite, invertible 6x6 matrix")
        z = np.asarray(self.zero_v, dtype=float)
        if z.shape != (6,) or not np.all(np.isfinite(z)):
            raise ValueError("BaseSensorCalibration.zero_v: expected 6 finite volts")

    def wrench(self, volts: np.ndarray) -> np.ndarray:
        return np.asarray(self.matrix) @ (np.asarray(volts, dtype=float) - np.asarray(self.zero_v))

    def volts(self, wrench: np.ndarray) -> np.ndarray:
        """The amplifier output for a wrench (what the emulator puts on channels 1..6)."""
        return np.linalg.solve(np.asarray(self.matrix), np.asarray(wrench, dtype=float)) + np.asarray(self.zero_v)


@dataclass
class DtAdc:
    """One scan of the ADC over a link: start it, poll it (bounded), read the channels as they are converted."""

    link: VmeLink
    layout: AdcLayout = field(default_factory=AdcLayout)
    first: int = 1
    last: int = 16
    read_channels: tuple[int, ...] = BASE_CHANNELS + BRIDGE_CHANNELS  # the grounded 7 and 8 are converted, not read
    max_polls: int = 16

    def __post_init__(self) -> None:
        if not (1 <= self.first <= self.last <= self.layout.channels):
            raise ValueError(f"DtAdc: scan {self.first}..{self.last} is not within channels 1..{self.layout.channels}")
        for c in self.read_channels:
            if not self.first <= c <= self.last:
                raise ValueError(f"DtAdc: channel {c} is read but not in the scan {self.first}..{self.last}")
        if self.max_polls < 1:
            raise ValueError(f"DtAdc.max_polls: expected >= 1, got {self.max_polls!r}")

    def start_ops(self) -> list[Op]:
        """Write the scan range, then start the conversion (2 writes)."""
        A16 = AddressSpace.A16
        return [Op(WRITE, A16, self.layout.scan_addr, (self.last << 8) | self.first), Op(WRITE, A16, self.layout.start_addr, 1)]

    def start(self) -> None:
        transact(self.link, self.start_ops())

    def collect(self) -> tuple[dict[int, int], int]:
        """Poll the status and read each wanted channel once converted: ({channel: word}, polls made).

        Raises :class:`AdcTimeout` if the scan is not over after ``max_polls`` polls.
        """
        A16 = AddressSpace.A16
        n_scan = self.last - self.first + 1
        pending = list(self.read_channels)
        data: dict[int, int] = {}
        polls = 0
        while pending:
            if polls >= self.max_polls:
                raise AdcTimeout(Status.TIMEOUT, f"ADC scan {self.first}..{self.last} unfinished after {polls} status polls "
                                 f"({len(data)} of {len(self.read_channels)} channels read)",
                                 aspace=A16, addr=self.layout.status_addr)
            status = self.link.read16(A16, self.layout.status_addr)
            polls += 1
            done = n_scan if status & ADC_DONE else min(status & 0xFF, n_scan)
            ready = [c for c in pending if c - self.first < done]
            if ready:
                words = transact(self.link, [Op(READ, A16, self.layout.data_addr(c)) for c in ready])
                data.update(zip(ready, words))
                pending = [c for c in pending if c not in data]
        return data, polls

    def set_solenoid_op(self, on: bool) -> Op:
        return Op(WRITE, AddressSpace.A16, self.layout.dout_addr, DOUT_SOLENOID if on else 0)


def channel_volts(data: dict[int, int], channels: Sequence[int]) -> np.ndarray:
    return np.array([counts_to_volts(data[c]) for c in channels])


__all__ += ["channel_volts"]
