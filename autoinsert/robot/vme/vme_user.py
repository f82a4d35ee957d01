"""The Linux ``vme_user`` driver as a :class:`~autoinsert.robot.vme.link.VmeLink`.

The staging driver (``drivers/staging/vme_user``) exposes master windows as
``/dev/bus/vme/m0`` .. ``m3``. A window is pointed at a region of the bus with
the ``VME_SET_MASTER`` ioctl and then read and written with ``pread`` /
``pwrite`` at offsets into the window: one 2-byte ``pread`` is one D16 cycle.

Facts used (``vme_user.h``, ``vme.h``)::

    struct vme_master {            /* __packed: 4+8+8+4+4+4 = 32 bytes */
        __u32 enable; __u64 vme_addr; __u64 size;
        __u32 aspace; __u32 cycle; __u32 dwidth;
    };
    #define VME_IOC_MAGIC 0xAE
    #define VME_SET_MASTER _IOW(VME_IOC_MAGIC, 4, struct vme_master)
    VME_A16 0x1, VME_A24 0x2; VME_SCT 0x1, VME_USER 0x2000, VME_DATA 0x8000; VME_D16 0x2

Two windows are needed: one on the A24 space for the PMAC DPRAM, one on the
A16 space for the Data Translation board. Bridges such as the Tsi148 need
64 KiB-aligned windows, hence the default sizes. VMEbus data are big-endian:
a word is decoded from the two bytes as the bus presents them (``byteorder``).

The ``_IOW`` encoding is the generic one (x86, ARM, RISC-V); PowerPC, MIPS,
SPARC and Alpha (many VME single-board computers are PowerPC) use a 3-bit
direction field and a 13-bit size, handled by :func:`ioc_layout`.
"""

from __future__ import annotations

import errno
import os
import platform
import struct
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from .link import AddressSpace, Op, Status, VmeError, check_address, check_word, one_by_one

__all__ = [
    "VME_IOC_MAGIC",
    "VME_A16",
    "VME_A24",
    "VME_SCT",
    "VME_USER",
    "VME_DATA",
    "VME_D16",
    "VME_MASTER_FORMAT",
    "VME_MASTER_SIZE",
    "ioc_layout",
    "IOW",
    "vme_set_master_request",
    "pack_vme_master",
    "MasterWindow",
    "default_windows",
    "VmeUserLink",
]

VME_IOC_MAGIC = 0xAE
VME_SET_MASTER_NR = 4
VME_A16 = 0x1
VME_A24 = 0x2
VME_SCT = 0x1
VME_USER = 0x2000
VME_DATA = 0x8000
VME_D16 = 0x2
VME_MASTER_FORMAT = "=IQQIII"  # native byte order, standard sizes, no padding (the struct is __packed)
VME_MASTER_SIZE = struct.calcsize(VME_MASTER_FORMAT)
assert VME_MASTER_SIZE == 32


@dataclass(frozen=True)
class IocLayout:
    """Bit layout of ioctl request numbers on one architecture family."""

    size_bits: int
    dir_bits: int
    write: int  # value of _IOC_WRITE

    @property
    def size_shift(self) -> int:
        return 16

    @property
    def dir_shift(self) -> int:
        return 16 + self.size_bits


_GENERIC = IocLayout(size_bits=14, dir_bits=2, write=1)
_POWERPC_LIKE = IocLayout(size_bits=13, dir_bits=3, write=4)


def ioc_layout(machine: str | None = None) -> IocLayout:
    """The ioctl encoding of ``machine`` (default: this one's ``platform.machine()``)."""
    m = (machine if machine is not None else platform.machine()).lower()
    if m.startswith(("ppc", "powerpc", "mips", "sparc", "alpha")):
        return _POWERPC_LIKE
    return _GENERIC


def IOW(type_: int, nr: int, size: int, layout: IocLayout | None = None) -> int:  # noqa: N802 (the kernel's name)
    """The kernel's ``_IOW(type, nr, size)``: a request that writes ``size`` bytes to the driver."""
    lay = layout or ioc_layout()
    if not (0 <= type_ < 256 and 0 <= nr < 256 and 0 <= size < (1 << lay.size_bits)):
        raise ValueError(f"_IOW: type {type_!r}, nr {nr!r} or size {size!r} out of range")
    return (lay.write << lay.dir_shift) | (size << lay.size_shift) | (type_ << 8) | nr


def vme_set_master_request(layout: IocLayout | None = None) -> int:
    """``VME_SET_MASTER`` = ``_IOW(0xAE, 4, struct vme_master)`` (0x4020AE04 on x86)."""
    return IOW(VME_IOC_MAGIC, VME_SET_MASTER_NR, VME_MASTER_SIZE, layout)


def pack_vme_master(enable: bool, vme_addr: int, size: int, aspace: int, cycle: int, dwidth: int) -> bytes:
    """The 32-byte packed ``struct vme_master``."""
    return struct.pack(VME_MASTER_FORMAT, int(bool(enable)), vme_addr, size, aspace, cycle, dwidth)


@dataclass(frozen=True)
class MasterWindow:
    """One ``vme_user`` master window: its device node and the bus region it maps."""

    device: str
    aspace: AddressSpace
    vme_addr: int
    size: int
    cycle: int = VME_SCT | VME_USER | VME_DATA
    dwidth: int = VME_D16

    def __post_init__(self) -> None:
        a = AddressSpace(self.aspace)
        if not (0 <= self.vme_addr and self.size > 0 and self.vme_addr + self.size <= a.size):
            raise ValueError(f"MasterWindow {self.device}: 0x{self.vme_addr:X} + 0x{self.size:X} is outside the {a.name} space")

    def covers(self, aspace: AddressSpace, addr: int) -> bool:
        return aspace == self.aspace and self.vme_addr <= addr and addr + 2 <= self.vme_addr + self.size


def default_windows(pmac_base: int = 0x700000, device_dir: str = "/dev/bus/vme") -> tuple[MasterWindow, MasterWindow]:
    """m0 on the A24 space around the PMAC DPRAM (64 KiB), m1 on the whole A16 space (Data Translation board)."""
    base = pmac_base & ~0xFFFF
    return (
        MasterWindow(f"{device_dir}/m0", AddressSpace.A24, base, 0x10000),
        MasterWindow(f"{device_dir}/m1", AddressSpace.A16, 0x0000, 0x10000),
    )


def _default_ioctl(fd: int, request: int, arg: bytes) -> Any:
    import fcntl

    return fcntl.ioctl(fd, request, arg)


class VmeUserLink:
    """VME transfers through ``vme_user`` master windows (``os.pread`` / ``os.pwrite`` at window offsets).

    ``opener`` and ``ioctl`` are the system calls (replaceable in tests, where a
    plain file stands in for the device node). Opening fails with a
    :class:`VmeError` that says what to do when the driver is absent.
    """

    def __init__(
        self,
        windows: Sequence[MasterWindow] | None = None,
        *,
        byteorder: str = "big",
        opener: Callable[[str, int], int] = os.open,
        ioctl: Callable[[int, int, bytes], Any] = _default_ioctl,
        set_master: bool = True,
    ) -> None:
        if byteorder not in ("big", "little"):
            raise ValueError(f"VmeUserLink.byteorder: expected 'big' or 'little', got {byteorder!r}")
        self.windows = tuple(windows) if windows is not None else default_windows()
        self.byteorder = byteorder
        self.lockstep = False
        self._fds: list[int] = []
        request = vme_set_master_request()
        try:
            for w in self.windows:
                fd = self._open(opener, w.device)
                self._fds.append(fd)
                if set_master:
                    arg = pack_vme_master(True, w.vme_addr, w.size, int(w.aspace), w.cycle, w.dwidth)
                    try:
                        ioctl(fd, request, arg)
                    except OSError as exc:
                        raise VmeError(Status.NOT_MAPPED, f"VME_SET_MASTER on {w.device} ({w.aspace.name} 0x{w.vme_addr:X}, "
                                       f"0x{w.size:X} bytes) failed: {os.strerror(exc.errno or errno.EIO)}") from None
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _open(opener: Callable[[str, int], int], device: str) -> int:
        try:
            return opener(device, os.O_RDWR)
        except FileNotFoundError:
            raise VmeError(Status.DISCONNECTED, f"no VME master window device {device}: the vme_user driver is not loaded "
                           "(modprobe a bridge driver such as vme_tsi148, then vme_user bus=0)") from None
        except PermissionError:
            raise VmeError(Status.DISCONNECTED, f"permission denied opening {device}: run as root or give the "
                           "control user access to /dev/bus/vme with a udev rule") from None
        except OSError as exc:
            raise VmeError(Status.DISCONNECTED, f"cannot open {device}: {exc.strerror}") from None

    def _window(self, aspace: AddressSpace, addr: int) -> tuple[int, int]:
        check_address(aspace, addr)
        for fd, w in zip(self._fds, self.windows):
            if w.covers(aspace, addr):
                return fd, addr - w.vme_addr
        if not self._fds:
            raise VmeError(Status.DISCONNECTED, "the VME link is closed", aspace=aspace, addr=addr)
        raise VmeError(Status.NOT_MAPPED, f"no master window maps {AddressSpace(aspace).name} 0x{addr:X}", aspace=aspace, addr=addr)

    def read16(self, aspace: AddressSpace, addr: int) -> int:
        fd, off = self._window(aspace, addr)
        try:
            data = os.pread(fd, 2, off)
        except OSError as exc:
            raise VmeError(Status.BUS_ERROR, f"VME read of {AddressSpace(aspace).name} 0x{addr:X} failed: {exc.strerror}",
                           aspace=aspace, addr=addr) from None
        if len(data) != 2:
            raise VmeError(Status.BUS_ERROR, f"VME read of {AddressSpace(aspace).name} 0x{addr:X} returned {len(data)} bytes",
                           aspace=aspace, addr=addr)
        return int.from_bytes(data, self.byteorder)  # type: ignore[arg-type]

    def write16(self, aspace: AddressSpace, addr: int, value: int) -> None:
        fd, off = self._window(aspace, addr)
        data = check_word(value).to_bytes(2, self.byteorder)  # type: ignore[arg-type]
        try:
            n = os.pwrite(fd, data, off)
        except OSError as exc:
            raise VmeError(Status.BUS_ERROR, f"VME write of {AddressSpace(aspace).name} 0x{addr:X} failed: {exc.strerror}",
                           aspace=aspace, addr=addr) from None
        if n != 2:
            raise VmeError(Status.BUS_ERROR, f"VME write of {AddressSpace(aspace).name} 0x{addr:X} wrote {n} bytes",
                           aspace=aspace, addr=addr)

    def transact(self, ops: Sequence[Op]) -> list[int]:
        return one_by_one(self, ops)

    def close(self) -> None:
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds = []

    def __enter__(self) -> "VmeUserLink":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
