"""PMAC DPRAM counts (hi-lo-hi consistency against a half-updating PLC), the ADC scan, and the scalings."""

import numpy as np
import pytest

from autoinsert.robot.vme.adc import (
    ADC_BUSY,
    ADC_DONE,
    AdcLayout,
    AdcTimeout,
    BaseSensorCalibration,
    DtAdc,
    counts_to_volts,
    volts_to_counts,
)
from autoinsert.robot.vme.link import READ, AddressSpace, Op
from autoinsert.robot.vme.pmac import (
    ENC_BUSY,
    InconsistentCount,
    PmacDpram,
    PmacLayout,
    dac_volts,
    dac_word,
    decode_count,
    encode_count,
    servovalve_current_a,
)
from autoinsert.robot.vme.tcp import TcpLink, parse_tcp_url
from sims.testbed import TestbedConfig
from sims.vme_emulator import EmulatorConfig, running_emulator


class ScriptedLink:
    """Registers in a dict; reads of an address can be scripted as a list of successive values."""

    def __init__(self, regs=None, scripts=None):
        self.regs = dict(regs or {})
        self.scripts = {k: list(v) for k, v in (scripts or {}).items()}
        self.log = []

    def read16(self, aspace, addr):
        self.log.append(("r", aspace, addr))
        s = self.scripts.get((aspace, addr))
        if s:
            return s.pop(0) if len(s) > 1 else s[0]
        return self.regs.get((aspace, addr), 0)

    def write16(self, aspace, addr, value):
        self.log.append(("w", aspace, addr, value))
        self.regs[(aspace, addr)] = value

    def close(self):
        pass


def test_24_bit_counts_round_trip_through_two_words():
    for c in (0, 1, -1, 4095, -4096, 65535, 65536, -65536, (1 << 23) - 1, -(1 << 23)):
        hi, lo = encode_count(c, seq=0x55)
        assert hi & ENC_BUSY == 0 and (hi >> 8) & 0x7F == 0x55
        assert decode_count(hi, lo) == c
    with pytest.raises(ValueError, match="does not fit 24 bits"):
        encode_count(1 << 23, 0)


def test_a_torn_triple_is_read_again_and_a_persistently_torn_one_faults():
    lay = PmacLayout()
    A24 = AddressSpace.A24
    lo_a, hi_a = lay.encoder_addrs(0)
    new_hi, new_lo = encode_count(65536, 2)
    old_hi, old_lo = encode_count(65535, 1)
    # first hi is old, lo is already new, second hi is new: torn -> a fresh triple, consistent this time
    link = ScriptedLink(scripts={(A24, hi_a): [old_hi, new_hi, new_hi, new_hi], (A24, lo_a): [new_lo, new_lo]})
    enc = PmacDpram(link, lay).read_encoders()
    assert enc.counts[0] == 65536 and enc.retries == 1
    assert sum(1 for e in link.log if e[2] in (lo_a, hi_a)) == 6  # hi lo hi, then hi lo hi again
    # a high word caught BUSY is torn too
    link = ScriptedLink(scripts={(A24, hi_a): [old_hi, new_hi | ENC_BUSY, new_hi, new_hi], (A24, lo_a): [old_lo, new_lo]})
    enc = PmacDpram(link, lay).read_encoders()
    assert enc.counts[0] == 65536 and enc.retries == 1
    busy = ScriptedLink(scripts={(A24, hi_a): [ENC_BUSY]})
    with pytest.raises(InconsistentCount, match="encoder 1: the count was still being copied after 3 re-reads"):
        PmacDpram(busy, lay, max_retries=3).read_encoders()


def test_a_half_updated_count_is_never_used_against_the_emulator():
    """The PLC copies word by word between the host's transfers, the count crossing a carry every scan."""
    values = {0: (65535, 65536), 1: (-1, 0), 2: (4095, 4096)}

    def source(scan):
        return [values[j][scan % 2] if j in values else 100 * j for j in range(6)]

    cfg = EmulatorConfig(testbed=TestbedConfig(receptacle=None, seed=3), plc_scan_s=300e-6)
    with running_emulator(cfg) as srv:
        srv.emulator.faults.encoder_source = source
        srv.emulator.faults.word_interleave = True
        link = TcpLink(*parse_tcp_url(srv.url))
        try:
            dpram = PmacDpram(link, PmacLayout(), max_retries=10)
            for _ in range(20):  # until PLC 1 has copied the test counts once
                if dpram.read_encoders().counts[5] == 500:
                    break
            retries = 0
            for _ in range(300):
                enc = dpram.read_encoders()
                retries += enc.retries
                for j, (a, b) in values.items():
                    assert enc.counts[j] in (a, b), f"joint {j + 1}: torn count {enc.counts[j]}"
                assert list(enc.counts[3:]) == [300, 400, 500]
            assert retries > 10  # the hazard was there and was caught
            # a plain two-word read does meet half-updated counts under the same PLC
            torn = 0
            lo_a, hi_a = PmacLayout().encoder_addrs(0)
            for _ in range(300):
                lo, hi = (link.transact([Op(READ, AddressSpace.A24, lo_a), Op(READ, AddressSpace.A24, hi_a)]))
                torn += decode_count(hi, lo) not in values[0]
            assert torn > 0
        finally:
            link.close()


def test_adc_scan_sequence_reads_the_live_channels_once_converted():
    lay = AdcLayout()
    A16 = AddressSpace.A16
    link = ScriptedLink(scripts={(A16, lay.status_addr): [ADC_BUSY | 4, ADC_BUSY | 12, ADC_DONE | 16]})
    adc = DtAdc(link, lay)
    adc.start()
    data, polls = adc.collect()
    assert polls == 3 and sorted(data) == [1, 2, 3, 4, 5, 6, 9, 10, 11, 12, 13, 14, 15, 16]
    assert link.log[:2] == [("w", A16, lay.scan_addr, (16 << 8) | 1), ("w", A16, lay.start_addr, 1)]
    reads = [e[2] for e in link.log[2:]]
    expect = ([lay.status_addr] + [lay.data_addr(c) for c in (1, 2, 3, 4)] + [lay.status_addr]
              + [lay.data_addr(c) for c in (5, 6, 9, 10, 11, 12)] + [lay.status_addr]
              + [lay.data_addr(c) for c in (13, 14, 15, 16)])
    assert reads == expect  # grounded 7 and 8 never read, each channel read once, after its conversion


def test_adc_that_never_finishes_times_out_after_the_poll_bound():
    lay = AdcLayout()
    link = ScriptedLink(scripts={(AddressSpace.A16, lay.status_addr): [ADC_BUSY]})
    adc = DtAdc(link, lay, max_polls=5)
    adc.start()
    with pytest.raises(AdcTimeout, match="ADC scan 1..16 unfinished after 5 status polls") as exc:
        adc.collect()
    assert exc.value.status != 0
    assert sum(1 for e in link.log if e[0] == "r") == 5


def test_scalings():
    assert counts_to_volts(0x7FFF) == pytest.approx(10 * 32767 / 32768)
    assert counts_to_volts(0x8000) == -10.0 and counts_to_volts(0) == 0.0
    assert volts_to_counts(12.0) == 0x7FFF and volts_to_counts(-12.0) == 0x8000 and volts_to_counts(-1e-3) == 0xFFFD
    assert dac_word(10.0) == 32767 and dac_word(-10.0) == (-32767) & 0xFFFF and dac_word(0.0) == 0
    assert dac_volts(dac_word(3.3)) == pytest.approx(3.3, abs=2e-4) and dac_volts(dac_word(-11)) == -10.0
    assert servovalve_current_a(9.64) == pytest.approx(8.0e-3, rel=1e-3)  # 8.30e-4 A/V: +-10 V -> +-8.3 mA
    cal = BaseSensorCalibration()
    w = np.array([10.0, -20.0, -1137.0, 3.0, 795.0, -1.0])
    np.testing.assert_allclose(cal.wrench(cal.volts(w)), w)
    assert np.all(np.abs(cal.volts(w)) < 10.0)
    with pytest.raises(ValueError, match="invertible 6x6"):
        BaseSensorCalibration(matrix=((0.0,) * 6,) * 6)


def test_layouts_are_validated():
    with pytest.raises(ValueError, match="the encoder block and the heartbeat word overlap"):
        PmacLayout(heartbeat_offset=0x010)
    with pytest.raises(ValueError, match="not an even region of the A24 space"):
        PmacLayout(base=0xFFF000)
    with pytest.raises(ValueError, match="outside the A16 space"):
        AdcLayout(base=0xFFF0)
