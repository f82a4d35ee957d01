"""Link URLs: build a :class:`VmeLink` or a ready :class:`VmeRobot` from one string.

- ``tcp://HOST:PORT`` -- the register-level emulator (``autoinsert hw emulate``);
  query options ``timeout_ms`` (per batch of transfers, default 200).
- ``vme:///dev/bus/vme`` -- the Linux ``vme_user`` driver (master windows m0 on
  A24 for the PMAC DPRAM, m1 on A16 for the Data Translation board); query
  options ``pmac`` (A24 base of the DPRAM, default 0x700000), ``adc`` (A16
  base of the ADC board, default 0x1000), ``byteorder`` (big).

Options common to both: ``rt=0`` (a lock-step emulator only: no real-time
pacing, run as fast as the emulator steps), ``fifo=PRIO`` (the SCHED_FIFO
priority the real-time loop asks for; default :data:`DEFAULT_FIFO_PRIORITY`,
``fifo=0`` asks for none). Where the policy is refused the loop runs on and
its report's ``sched`` says so (``run --robot vme`` prints a warning).
"""

from __future__ import annotations

from typing import Any
from urllib.parse import parse_qs, urlsplit

from .adc import AdcLayout
from .backend import VmeConfig, VmeRobot
from .link import VmeLink
from .pmac import PmacLayout
from .rt_loop import RtLoop

__all__ = ["open_link", "open_robot", "link_kind", "LINK_SCHEMES", "DEFAULT_FIFO_PRIORITY"]

DEFAULT_FIFO_PRIORITY = 80

LINK_SCHEMES = ("tcp", "vme")
_KNOWN = {"timeout_ms", "pmac", "adc", "byteorder", "rt", "fifo"}


def _options(url: str) -> tuple[Any, dict[str, str]]:
    parts = urlsplit(url)
    if parts.scheme not in LINK_SCHEMES:
        raise ValueError(f"link URL {url!r}: unknown scheme {parts.scheme or '(none)'!r}; use tcp://HOST:PORT for the "
                         "emulator or vme:///dev/bus/vme for the vme_user driver")
    opts = {k: v[-1] for k, v in parse_qs(parts.query, keep_blank_values=True).items()}
    unknown = sorted(set(opts) - _KNOWN)
    if unknown:
        raise ValueError(f"link URL {url!r}: unknown option {unknown[0]!r} (known: {', '.join(sorted(_KNOWN))})")
    return parts, opts


def _int(url: str, name: str, text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise ValueError(f"link URL {url!r}: option {name}={text!r} is not an integer") from None


def link_kind(url: str) -> str:
    """``emulator`` for a ``tcp://`` link, ``hardware`` for ``vme://`` (ValueError for any other URL)."""
    parts, _ = _options(url)
    return "emulator" if parts.scheme == "tcp" else "hardware"


def open_link(url: str) -> VmeLink:
    """The link a URL names (connected); ValueError for a malformed URL, VmeError if it cannot be reached."""
    parts, opts = _options(url)
    if parts.scheme == "tcp":
        from .tcp import TcpLink, parse_tcp_url

        host, port = parse_tcp_url(url.split("?")[0])
        timeout = _int(url, "timeout_ms", opts.get("timeout_ms", "200")) / 1000.0
        if timeout <= 0:
            raise ValueError(f"link URL {url!r}: timeout_ms must be > 0")
        return TcpLink(host, port, timeout_s=timeout)
    from .vme_user import VmeUserLink, default_windows

    device_dir = parts.path.rstrip("/") or "/dev/bus/vme"
    pmac = _int(url, "pmac", opts.get("pmac", "0x700000"))
    byteorder = opts.get("byteorder", "big")
    if byteorder not in ("big", "little"):
        raise ValueError(f"link URL {url!r}: byteorder must be big or little")
    return VmeUserLink(default_windows(pmac, device_dir), byteorder=byteorder)


def open_robot(url: str, config: VmeConfig | None = None, **kw: Any) -> VmeRobot:
    """A :class:`VmeRobot` (unconfigured) on the link ``url`` names; what ``autoinsert run --robot vme --link URL`` calls."""
    parts, opts = _options(url)
    if config is None:
        pm = PmacLayout(base=_int(url, "pmac", opts["pmac"])) if "pmac" in opts else PmacLayout()
        ad = AdcLayout(base=_int(url, "adc", opts["adc"])) if "adc" in opts else AdcLayout()
        config = VmeConfig(pmac=pm, adc=ad)
    link = open_link(url)
    try:
        rt = opts.get("rt", "1") not in ("0", "false", "no")
        if "loop" not in kw:
            if rt:
                fifo: int | None = _int(url, "fifo", opts["fifo"]) if "fifo" in opts else DEFAULT_FIFO_PRIORITY
                fifo = fifo or None  # fifo=0: do not ask
                from ..model import default_model

                period = (kw.get("model") or default_model()).period_s
                kw["loop"] = RtLoop(period, fifo_priority=fifo, history=config.history)
            else:
                if not getattr(link, "lockstep", False):
                    raise ValueError(f"link URL {url!r}: rt=0 needs a lock-step emulator (this link is real time)")
                kw["loop"] = None
        return VmeRobot(link, config, **kw)
    except BaseException:
        link.close()
        raise
