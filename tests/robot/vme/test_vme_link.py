"""The link layer: vme_user struct and ioctl packing, pread/pwrite offsets, statuses, transfer counting."""

import os
import struct

import pytest

from autoinsert.robot.vme.link import (
    READ,
    WRITE,
    AddressSpace,
    Op,
    Status,
    TransferCounter,
    VmeError,
    transact,
    vme_in,
    vme_out,
)
from autoinsert.robot.vme.vme_user import (
    IOW,
    VME_A16,
    VME_A24,
    VME_D16,
    VME_DATA,
    VME_MASTER_SIZE,
    VME_SCT,
    VME_USER,
    MasterWindow,
    VmeUserLink,
    default_windows,
    ioc_layout,
    pack_vme_master,
    vme_set_master_request,
)


def test_vme_master_is_the_packed_32_byte_struct():
    assert VME_MASTER_SIZE == 4 + 8 + 8 + 4 + 4 + 4 == 32
    raw = pack_vme_master(True, 0x700000, 0x10000, VME_A24, VME_SCT | VME_USER | VME_DATA, VME_D16)
    assert len(raw) == 32
    # same bytes as the explicit little-endian packing on a little-endian host, field by field
    if struct.pack("=I", 1) == struct.pack("<I", 1):
        assert raw == struct.pack("<IQQIII", 1, 0x700000, 0x10000, 0x2, 0xA001, 0x2)
    enable, addr, size, aspace, cycle, dwidth = struct.unpack("=IQQIII", raw)
    assert (enable, addr, size, aspace, cycle, dwidth) == (1, 0x700000, 0x10000, 2, 0xA001, 2)
    assert (VME_A16, VME_A24, VME_D16) == (0x1, 0x2, 0x2) == (AddressSpace.A16, AddressSpace.A24, 0x2)


def test_vme_set_master_is_iow_magic_ae_nr_4():
    # generic encoding: dir (write = 1) << 30 | size << 16 | type << 8 | nr
    assert vme_set_master_request(ioc_layout("x86_64")) == (1 << 30) | (32 << 16) | (0xAE << 8) | 4 == 0x4020AE04
    assert vme_set_master_request(ioc_layout("aarch64")) == 0x4020AE04
    # PowerPC (many VME boards): 3-bit direction, write = 4, 13-bit size
    assert vme_set_master_request(ioc_layout("ppc64")) == (4 << 29) | (32 << 16) | (0xAE << 8) | 4 == 0x8020AE04
    with pytest.raises(ValueError):
        IOW(0xAE, 4, 1 << 14, ioc_layout("x86_64"))


def _device(tmp_path, name, size=0x10000):
    path = tmp_path / name
    path.write_bytes(bytes(size))
    return str(path)


def test_pread_pwrite_at_window_offsets_on_a_stand_in_device(tmp_path):
    m0, m1 = _device(tmp_path, "m0"), _device(tmp_path, "m1")
    calls = []
    windows = (MasterWindow(m0, AddressSpace.A24, 0x700000, 0x10000), MasterWindow(m1, AddressSpace.A16, 0x0, 0x10000))
    link = VmeUserLink(windows, ioctl=lambda fd, req, arg: calls.append((fd, req, arg)))
    try:
        assert [c[1] for c in calls] == [vme_set_master_request()] * 2
        assert calls[0][2] == pack_vme_master(True, 0x700000, 0x10000, VME_A24, VME_SCT | VME_USER | VME_DATA, VME_D16)
        assert calls[1][2] == pack_vme_master(True, 0x0, 0x10000, VME_A16, VME_SCT | VME_USER | VME_DATA, VME_D16)
        link.write16(AddressSpace.A24, 0x700042, 0xBEEF)
        link.write16(AddressSpace.A16, 0x1006, 0x0001)
        assert link.read16(AddressSpace.A24, 0x700042) == 0xBEEF
        assert link.read16(AddressSpace.A16, 0x1006) == 1
        assert transact(link, [Op(WRITE, AddressSpace.A24, 0x700000, 0x1234), Op(READ, AddressSpace.A24, 0x700000)]) == [0, 0x1234]
    finally:
        link.close()
    a24 = open(m0, "rb").read()
    assert a24[0x42:0x44] == b"\xbe\xef"  # the offset is addr - window base; VMEbus words are big-endian
    assert a24[0:2] == b"\x12\x34"
    assert open(m1, "rb").read()[0x1006:0x1008] == b"\x00\x01"


def test_addresses_outside_any_window_or_odd_are_refused(tmp_path):
    link = VmeUserLink((MasterWindow(_device(tmp_path, "m0"), AddressSpace.A24, 0x700000, 0x10000),), ioctl=lambda *a: None)
    try:
        with pytest.raises(VmeError, match="no master window maps A24 0x800000") as exc:
            link.read16(AddressSpace.A24, 0x800000)
        assert exc.value.status == Status.NOT_MAPPED
        with pytest.raises(VmeError, match="not an even address"):
            link.read16(AddressSpace.A24, 0x700001)
        with pytest.raises(VmeError, match="not an even address of the A16 space"):
            link.read16(AddressSpace.A16, 0x10000)
        with pytest.raises(VmeError, match="not a 16-bit word"):
            link.write16(AddressSpace.A24, 0x700000, 0x10000)
        assert vme_in(link, 0x800000, True) == (Status.NOT_MAPPED, 0)
        assert vme_out(link, 0x700000, 7, True) == 0
        assert vme_in(link, 0x700000, True) == (0, 7)
    finally:
        link.close()


def test_missing_driver_fails_with_a_sentence(tmp_path):
    with pytest.raises(VmeError, match="no VME master window device .*/m0: the vme_user driver is not loaded") as exc:
        VmeUserLink(default_windows(device_dir=str(tmp_path / "nonexistent")))
    assert exc.value.status != 0
    assert isinstance(exc.value, OSError)


def test_failed_set_master_closes_and_reports(tmp_path):
    opened = []

    def opener(path, flags):
        fd = os.open(path, flags)
        opened.append(fd)
        return fd

    def ioctl(fd, req, arg):
        raise OSError(22, "Invalid argument")

    with pytest.raises(VmeError, match="VME_SET_MASTER on .*m0 .*failed: Invalid argument"):
        VmeUserLink((MasterWindow(_device(tmp_path, "m0"), AddressSpace.A24, 0x700000, 0x10000),), opener=opener, ioctl=ioctl)
    with pytest.raises(OSError):
        os.fstat(opened[0])  # closed again


def test_transfer_counter_counts_each_16_bit_transfer(tmp_path):
    inner = VmeUserLink((MasterWindow(_device(tmp_path, "m1"), AddressSpace.A16, 0, 0x10000),), ioctl=lambda *a: None)
    c = TransferCounter(inner)
    c.write16(AddressSpace.A16, 0x1000, 5)
    c.read16(AddressSpace.A16, 0x1000)
    transact(c, [Op(READ, AddressSpace.A16, 0x1000)] * 3)
    assert c.close_tick() == 5
    c.read16(AddressSpace.A16, 0x1000)
    assert c.close_tick() == 1
    s = c.stats
    assert (s.ticks, s.total, s.max, s.last, s.mean) == (2, 6, 5, 1, 3.0)
    c.close()
