"""The VME hardware link to the Titan II controller (thesis 2.2.1, 2.2.2, Appendix A).

- :mod:`.link`: the :class:`VmeLink` protocol (``VMEIn``/``VMEOut`` semantics), :class:`TransferCounter`;
- :mod:`.vme_user`: the Linux ``vme_user`` driver; :mod:`.tcp`: the emulator's TCP link;
- :mod:`.pmac`: the PMAC DPRAM blocks (encoders, DACs, heartbeat, watchdog) and servovalve scaling;
- :mod:`.adc`: the Data Translation ADC scan, the AMTI calibration, the solenoid output;
- :mod:`.backend`: :class:`VmeRobot`, the robot interface over the link, with its faults;
- :mod:`.rt_loop`: the fixed 10 ms loop; :mod:`.connect`: link URLs; :mod:`.commands`: ``autoinsert hw``.
"""

from .adc import AdcLayout, AdcTimeout, BaseSensorCalibration, DtAdc
from .backend import FAULTS, VmeConfig, VmeRobot
from .connect import open_link, open_robot
from .link import AddressSpace, Status, TransferCounter, VmeError, VmeLink, vme_in, vme_out
from .pmac import PmacDpram, PmacLayout
from .rt_loop import LoopStats, RtLoop

__all__ = [
    "AddressSpace",
    "AdcLayout",
    "AdcTimeout",
    "BaseSensorCalibration",
    "DtAdc",
    "FAULTS",
    "LoopStats",
    "PmacDpram",
    "PmacLayout",
    "RtLoop",
    "Status",
    "TransferCounter",
    "VmeConfig",
    "VmeError",
    "VmeLink",
    "VmeRobot",
    "open_link",
    "open_robot",
    "vme_in",
    "vme_out",
]
