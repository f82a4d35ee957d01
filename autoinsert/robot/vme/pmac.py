"""The PMAC's dual-port RAM: the blocks its PLC programs fill with encoder counts and empty into the DACs.

Thesis 2.2.1: with the PMAC's servo loops off, one PLC program continually
copies the encoder registers to a DPRAM block and another copies a DPRAM
block into the DAC registers, so a VME master reads positions and writes
valve commands as plain 16-bit words on the A24 space.

Register map (:class:`PmacLayout`; word addresses relative to ``base``, all configurable):

====================  =========================================================
``0x000 + 4 j``       encoder ``j`` (0..5) low word (bits 15..0 of the count)
``0x002 + 4 j``       encoder ``j`` high word: bit 15 ``BUSY``, bits 14..8 copy
                      sequence, bits 7..0 count bits 23..16
``0x018``             PLC heartbeat: +1 every PLC scan
``0x040 + 2 j``       DAC ``j`` command, 16-bit two's complement (+-32767 = +-10 V)
``0x04C``             host watchdog: the host writes a new value every tick
====================  =========================================================

The PLC programs (loaded once from the 68030, thesis 2.2.2) are:

- PLC 1, each scan: ``heartbeat += 1``; for each encoder, write its high word
  with ``BUSY`` set, then the low word, then the high word with ``BUSY`` clear
  and the scan's 7-bit sequence number.
- PLC 2, each scan: copy the six DAC words to the DAC registers, unless
  PLC 3 has tripped.
- PLC 3: if the host watchdog word has not changed for the watchdog time,
  write zero to the DACs and drop the interlock output in series with the
  hydraulic solenoid relay.

24-bit counts and the consistency check
---------------------------------------
A count is two words and the PLC writes them one after the other, so a
reader can meet a half-updated value (the low word of the new count with the
high word of the old: a 65536-count error at a carry). The reader reads
``hi, lo, hi`` and uses the value only if both high words are equal and not
``BUSY``; otherwise it reads again (``lo, hi`` with the second high word as the
new first, at most ``max_retries`` times). Equal high words mean no PLC write
of that count started or finished between them: a write in between would
have left ``BUSY`` or changed the sequence bits, so the low word read between
them belongs to the same copy. (The sequence number only repeats after 128
scans, far longer than the three reads take.) A re-read is a whole new
triple issued back to back, never one that reuses a high word read earlier:
the three reads must fall within one PLC scan. The check costs one transfer
per count over a plain two-word read, and three per re-read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..interface import DAC_LIMIT_V
from ..model import default_model
from .link import READ, WRITE, AddressSpace, Op, Status, VmeError, VmeLink, transact

__all__ = [
    "ENC_BUSY",
    "SEQ_SHIFT",
    "SEQ_MASK",
    "DAC_FULL_SCALE",
    "PmacLayout",
    "EncoderRead",
    "InconsistentCount",
    "PmacDpram",
    "encode_count",
    "decode_count",
    "plc_encoder_writes",
    "dac_word",
    "dac_volts",
    "servovalve_current_a",
    "SERVOVALVE_AMP_PER_VOLT",
]

ENC_BUSY = 0x8000
SEQ_SHIFT = 8
SEQ_MASK = 0x7F
DAC_FULL_SCALE = 32767
SERVOVALVE_AMP_PER_VOLT = default_model().servovalve_amp_per_volt  # 8.30e-4 A/V (thesis eq. 2-1)


def _signed16(word: int) -> int:
    return word - 0x10000 if word & 0x8000 else word


def dac_word(volts: float) -> int:
    """The DAC word for ``volts`` (saturated at +-10 V): 16-bit two's complement, 32767 = +10 V."""
    v = min(max(float(volts), -DAC_LIMIT_V), DAC_LIMIT_V)
    return int(round(v / DAC_LIMIT_V * DAC_FULL_SCALE)) & 0xFFFF


def dac_volts(word: int) -> float:
    """The DAC output [V] of a DAC word."""
    return max(-DAC_LIMIT_V, _signed16(word) * DAC_LIMIT_V / DAC_FULL_SCALE)


def servovalve_current_a(volts: float | np.ndarray) -> float | np.ndarray:
    """Servovalve current [A] the power stage drives for a DAC voltage: 8.30e-4 A/V (thesis eq. 2-1, Figure 10)."""
    return SERVOVALVE_AMP_PER_VOLT * np.asarray(volts, dtype=float) if isinstance(volts, np.ndarray) else SERVOVALVE_AMP_PER_VOLT * float(volts)


def encode_count(count: int, seq: int) -> tuple[int, int]:
    """(high word, low word) of a 24-bit signed ``count`` copied in PLC scan ``seq`` (BUSY clear)."""
    if not -(1 << 23) <= count < (1 << 23):
        raise ValueError(f"encoder count {count} does not fit 24 bits")
    c = count & 0xFFFFFF
    return ((seq & SEQ_MASK) << SEQ_SHIFT) | (c >> 16), c & 0xFFFF


def decode_count(hi: int, lo: int) -> int:
    """The signed 24-bit count of a consistent (high, low) word pair."""
    c = ((hi & 0xFF) << 16) | lo
    return c - (1 << 24) if c & 0x800000 else c


def plc_encoder_writes(layout: "PmacLayout", j: int, count: int, seq: int) -> list[tuple[int, int]]:
    """The (address, word) writes PLC 1 makes to copy encoder ``j``: high with BUSY, low, high."""
    hi, lo = encode_count(count, seq)
    a_lo, a_hi = layout.encoder_addrs(j)
    return [(a_hi, hi | ENC_BUSY), (a_lo, lo), (a_hi, hi)]


@dataclass(frozen=True)
class PmacLayout:
    """Where the PLC programs put things in the DPRAM (byte addresses on the A24 space)."""

    base: int = 0x700000
    encoder_offset: int = 0x000
    heartbeat_offset: int = 0x018
    dac_offset: int = 0x040
    host_watchdog_offset: int = 0x04C
    size: int = 0x4000  # 8 K x 16 dual-port RAM option
    axes: int = 6

    def __post_init__(self) -> None:
        if not (0 <= self.base and self.base + self.size <= AddressSpace.A24.size and self.base % 2 == 0):
            raise ValueError(f"PmacLayout.base: 0x{self.base:X} + size 0x{self.size:X} is not an even region of the A24 space")
        regions = {
            "encoder block": (self.encoder_offset, 4 * self.axes),
            "heartbeat word": (self.heartbeat_offset, 2),
            "DAC block": (self.dac_offset, 2 * self.axes),
            "host watchdog word": (self.host_watchdog_offset, 2),
        }
        spans = []
        for name, (off, n) in regions.items():
            if off % 2 or off < 0 or off + n > self.size:
                raise ValueError(f"PmacLayout: the {name} at offset 0x{off:X} is odd or outside the DPRAM (0x{self.size:X} bytes)")
            spans.append((off, off + n, name))
        spans.sort()
        for (a0, a1, n0), (b0, b1, n1) in zip(spans, spans[1:]):
            if b0 < a1:
                raise ValueError(f"PmacLayout: the {n0} and the {n1} overlap")

    def encoder_addrs(self, j: int) -> tuple[int, int]:
        """(low word, high word) addresses of encoder ``j``."""
        a = self.base + self.encoder_offset + 4 * j
        return a, a + 2

    def dac_addr(self, j: int) -> int:
        return self.base + self.dac_offset + 2 * j

    @property
    def heartbeat_addr(self) -> int:
        return self.base + self.heartbeat_offset

    @property
    def host_watchdog_addr(self) -> int:
        return self.base + self.host_watchdog_offset


class InconsistentCount(VmeError):
    """A count was still changing after every retry of the hi-lo-hi read."""


@dataclass(frozen=True)
class EncoderRead:
    """One consistent read of the encoder block."""

    counts: np.ndarray  # int64 (axes,)
    seq: tuple[int, ...]  # copy sequence of each count
    heartbeat: int
    retries: int  # extra hi-lo-hi rounds needed (each 2 or 3 transfers)


@dataclass
class PmacDpram:
    """Reads and writes of the DPRAM blocks over a link (batched in order: see :func:`transact`).

    ``max_retries``: re-reads (a fresh hi-lo-hi triple each) of a count caught mid-copy before giving up.
    """

    link: VmeLink
    layout: PmacLayout = field(default_factory=PmacLayout)
    max_retries: int = 3

    def encoder_ops(self) -> list[Op]:
        """hi, lo, hi for each encoder, then the heartbeat word (3 x axes + 1 reads)."""
        A24 = AddressSpace.A24
        ops: list[Op] = []
        for j in range(self.layout.axes):
            lo, hi = self.layout.encoder_addrs(j)
            ops += [Op(READ, A24, hi), Op(READ, A24, lo), Op(READ, A24, hi)]
        ops.append(Op(READ, A24, self.layout.heartbeat_addr))
        return ops

    def decode_encoders(self, words: Sequence[int]) -> EncoderRead:
        """Check each hi-lo-hi triple of ``words`` (the replies to :meth:`encoder_ops`), re-reading torn ones."""
        n = self.layout.axes
        his = [words[3 * j] for j in range(n)]
        los = [words[3 * j + 1] for j in range(n)]
        his2 = [words[3 * j + 2] for j in range(n)]
        heartbeat = words[3 * n]
        bad = [j for j in range(n) if not _consistent(his[j], his2[j])]
        retries = 0
        while bad:
            if retries >= self.max_retries:
                j = bad[0]
                raise InconsistentCount(Status.BUS_ERROR, f"encoder {j + 1}: the count was still being copied after "
                                        f"{self.max_retries} re-reads (high words 0x{his[j]:04X} / 0x{his2[j]:04X})",
                                        aspace=AddressSpace.A24, addr=self.layout.encoder_addrs(j)[1])
            retries += 1
            ops: list[Op] = []
            for j in bad:  # a whole fresh triple: the three reads must fall within one PLC scan
                lo_a, hi_a = self.layout.encoder_addrs(j)
                ops += [Op(READ, AddressSpace.A24, hi_a), Op(READ, AddressSpace.A24, lo_a), Op(READ, AddressSpace.A24, hi_a)]
            got = transact(self.link, ops)
            for i, j in enumerate(bad):
                his[j], los[j], his2[j] = got[3 * i], got[3 * i + 1], got[3 * i + 2]
            bad = [j for j in bad if not _consistent(his[j], his2[j])]
        counts = np.array([decode_count(his[j], los[j]) for j in range(n)], dtype=np.int64)
        seq = tuple((his[j] >> SEQ_SHIFT) & SEQ_MASK for j in range(n))
        return EncoderRead(counts, seq, heartbeat, retries)

    def read_encoders(self) -> EncoderRead:
        return self.decode_encoders(transact(self.link, self.encoder_ops()))

    def dac_ops(self, volts: Sequence[float], watchdog: int) -> list[Op]:
        """The six DAC words, then the host watchdog word (axes + 1 writes)."""
        A24 = AddressSpace.A24
        ops = [Op(WRITE, A24, self.layout.dac_addr(j), dac_word(v)) for j, v in enumerate(volts)]
        ops.append(Op(WRITE, A24, self.layout.host_watchdog_addr, watchdog & 0xFFFF))
        return ops

    def write_dacs(self, volts: Sequence[float], watchdog: int) -> None:
        if len(volts) != self.layout.axes:
            raise ValueError(f"write_dacs: expected {self.layout.axes} voltages, got {len(volts)}")
        transact(self.link, self.dac_ops(volts, watchdog))


def _consistent(hi1: int, hi2: int) -> bool:
    return hi1 == hi2 and not hi1 & ENC_BUSY
