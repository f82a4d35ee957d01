"""The VMEbus link: 16-bit transfers in the A16 or A24 address space (thesis Appendix A.1).

The thesis' PC VME link driver offers two calls::

    int VMEIn(unsigned long vme_addr, int *vme_data, char a24);   /* non-zero on error */
    int VMEOut(unsigned long vme_addr, int vme_data, char a24);

:class:`VmeLink` is the same contract in Python: :meth:`VmeLink.read16` /
:meth:`VmeLink.write16` move one 16-bit word at a byte address of the A16
(Data Translation ADC) or A24 (PMAC DPRAM) space, and a failed transfer raises
:class:`VmeError` carrying the driver's non-zero status. :func:`vme_in` and
:func:`vme_out` give the literal status-code form for code ported from C.

A link may also offer ``transact(ops)``: several transfers issued in order in
one go (a network link pipelines them; each is still one bus cycle and is
counted as one). :func:`transact` falls back to one call per transfer.

:class:`TransferCounter` wraps any link and counts the 16-bit transfers of
each control tick (the thesis' budget: about 10 us each, fewer than 50 per
10 ms tick).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Iterable, Protocol, Sequence, runtime_checkable

import numpy as np

__all__ = [
    "AddressSpace",
    "Status",
    "VmeError",
    "VmeLink",
    "Op",
    "READ",
    "WRITE",
    "check_address",
    "status_name",
    "check_word",
    "transact",
    "one_by_one",
    "vme_in",
    "vme_out",
    "TransferCounter",
    "TransferStats",
]


class AddressSpace(enum.IntEnum):
    """VMEbus address spaces, numbered as the Linux ``vme_user`` driver's ``VME_A16`` / ``VME_A24``."""

    A16 = 0x1
    A24 = 0x2

    @property
    def size(self) -> int:
        return 1 << (16 if self is AddressSpace.A16 else 24)


class Status(enum.IntEnum):
    """Non-zero driver statuses (0 is success, as in ``VMEIn``/``VMEOut``)."""

    OK = 0
    BUS_ERROR = 1  # no DTACK / BERR: nothing answers at that address
    TIMEOUT = 2  # the link did not answer in time
    DISCONNECTED = 3  # the link is closed or broken
    BAD_ADDRESS = 4  # outside the address space or not 16-bit aligned
    REFUSED = 5  # another controller holds the link
    PROTOCOL = 6  # a malformed frame on a network link
    NOT_MAPPED = 7  # no master window covers the address


class VmeError(OSError):
    """A VMEbus transfer (or the link itself) failed; ``status`` is the driver's non-zero status."""

    def __init__(self, status: int, message: str, *, aspace: AddressSpace | None = None, addr: int | None = None) -> None:
        super().__init__(message)
        self.status = int(status)
        self.aspace = aspace
        self.addr = addr

    def __str__(self) -> str:  # OSError's own __str__ would print the args tuple
        return str(self.args[0])


def status_name(status: int) -> str:
    """A readable name of a driver status ("bus error", "status 42")."""
    try:
        return Status(status).name.lower().replace("_", " ")
    except ValueError:
        return f"status {status}"


def check_address(aspace: AddressSpace, addr: int) -> None:
    """Refuse an address outside ``aspace`` or not 16-bit aligned (``Status.BAD_ADDRESS``)."""
    a = AddressSpace(aspace)
    if not isinstance(addr, (int, np.integer)) or isinstance(addr, bool) or not (0 <= addr < a.size) or addr % 2:
        raise VmeError(Status.BAD_ADDRESS, f"VME address {addr!r} is not an even address of the {a.name} space "
                       f"(0x0..0x{a.size - 2:X})", aspace=a, addr=addr if isinstance(addr, int) else None)


def check_word(value: int) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or not (0 <= value <= 0xFFFF):
        raise VmeError(Status.BAD_ADDRESS, f"VME data {value!r} is not a 16-bit word (0..0xFFFF)")
    return int(value)


@runtime_checkable
class VmeLink(Protocol):
    """16-bit data transfers on the VMEbus; every failure raises :class:`VmeError` (non-zero status)."""

    def read16(self, aspace: AddressSpace, addr: int) -> int:
        """The 16-bit word at byte address ``addr`` of ``aspace`` (0..0xFFFF)."""
        ...

    def write16(self, aspace: AddressSpace, addr: int, value: int) -> None:
        """Write the 16-bit ``value`` at byte address ``addr`` of ``aspace``."""
        ...

    def close(self) -> None: ...


READ = 0
WRITE = 1


@dataclass(frozen=True)
class Op:
    """One transfer of a batch: ``kind`` READ or WRITE; ``value`` only for writes."""

    kind: int
    aspace: AddressSpace
    addr: int
    value: int = 0


def transact(link: VmeLink, ops: Sequence[Op]) -> list[int]:
    """Issue ``ops`` in order; returns one word per op (the data read; 0 for a write).

    Uses the link's own pipelined ``transact`` when it has one. The first
    failing transfer raises :class:`VmeError`; the transfers before it happened.
    """
    native = getattr(link, "transact", None)
    if native is not None:
        return native(ops)
    return one_by_one(link, ops)


def one_by_one(link: VmeLink, ops: Sequence[Op]) -> list[int]:
    """``ops`` as single ``read16``/``write16`` calls, in order (a link without pipelining)."""
    out = []
    for op in ops:
        if op.kind == READ:
            out.append(link.read16(op.aspace, op.addr))
        else:
            link.write16(op.aspace, op.addr, op.value)
            out.append(0)
    return out


def vme_in(link: VmeLink, vme_addr: int, a24: bool) -> tuple[int, int]:
    """``VMEIn`` of Appendix A.1: ``(status, data)``, status non-zero on error (then data is 0)."""
    try:
        return 0, link.read16(AddressSpace.A24 if a24 else AddressSpace.A16, vme_addr)
    except VmeError as exc:
        return exc.status or int(Status.BUS_ERROR), 0


def vme_out(link: VmeLink, vme_addr: int, vme_data: int, a24: bool) -> int:
    """``VMEOut`` of Appendix A.1: the status, non-zero on error."""
    try:
        link.write16(AddressSpace.A24 if a24 else AddressSpace.A16, vme_addr, vme_data)
        return 0
    except VmeError as exc:
        return exc.status or int(Status.BUS_ERROR)


@dataclass(frozen=True)
class TransferStats:
    """Transfers per control tick over the ticks closed so far."""

    ticks: int
    total: int
    last: int
    max: int
    mean: float

    def as_dict(self) -> dict[str, float | int]:
        return {"ticks": self.ticks, "total": self.total, "last": self.last, "max": self.max, "mean": self.mean}


class TransferCounter:
    """A :class:`VmeLink` that counts the 16-bit transfers passing through it, per control tick.

    :meth:`close_tick` ends the current tick's count (the backend calls it at
    each tick boundary); :attr:`current` is the count of the open tick.
    Transfers that fail are counted too (they took bus time).
    """

    def __init__(self, link: VmeLink) -> None:
        self.link = link
        self.current = 0
        self.total = 0
        self._ticks = 0
        self._closed_total = 0
        self._last = 0
        self._max = 0

    # -- VmeLink ----------------------------------------------------------------------------
    def read16(self, aspace: AddressSpace, addr: int) -> int:
        self.current += 1
        self.total += 1
        return self.link.read16(aspace, addr)

    def write16(self, aspace: AddressSpace, addr: int, value: int) -> None:
        self.current += 1
        self.total += 1
        self.link.write16(aspace, addr, value)

    def transact(self, ops: Sequence[Op]) -> list[int]:
        self.current += len(ops)
        self.total += len(ops)
        return transact(self.link, ops)

    def close(self) -> None:
        self.link.close()

    def __getattr__(self, name: str):  # sync(), lockstep, ... of the wrapped link
        if name == "link":
            raise AttributeError(name)
        return getattr(self.link, name)

    # -- counting ---------------------------------------------------------------------------
    def close_tick(self) -> int:
        """End the current tick; returns its transfer count."""
        n = self.current
        self._ticks += 1
        self._closed_total += n
        self._last = n
        self._max = max(self._max, n)
        self.current = 0
        return n

    def discard_tick(self) -> None:
        """Forget the open tick's count (set-up transfers outside the control loop)."""
        self.current = 0

    def reset(self) -> None:
        self.current = 0
        self._ticks = self._closed_total = self._last = self._max = 0

    @property
    def stats(self) -> TransferStats:
        mean = self._closed_total / self._ticks if self._ticks else 0.0
        return TransferStats(self._ticks, self._closed_total, self._last, self._max, mean)


def words(values: Iterable[int]) -> list[int]:
    """Validate an iterable of 16-bit words."""
    return [check_word(v) for v in values]
