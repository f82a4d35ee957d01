"""A :class:`~autoinsert.robot.vme.link.VmeLink` over TCP, to the register-level emulator (``sims/vme_emulator.py``).

Wire protocol (little-endian, one reply per request, in order; requests may be pipelined):

- request, 8 bytes ``<BBHI``: ``op``, ``aspace`` (or role), ``value`` (u16), ``addr`` (u32);
- reply, 4 bytes ``<BBH``: ``status`` (0 = ok, else a :class:`~autoinsert.robot.vme.link.Status`),
  ``flags``, ``value`` (the word read; for ``TRUTH`` the length of the JSON that follows).

========  =====  ================================================================
op        code   meaning
========  =====  ================================================================
READ      0x01   one D16 read of ``aspace``/``addr``
WRITE     0x02   one D16 write of ``value``
HELLO     0x10   first frame: ``aspace`` = role (0 controller, 1 observer),
                 ``value`` = protocol version, ``addr`` = :data:`MAGIC`; the reply's
                 ``value`` bit 0 says the emulator runs lock-step. A second
                 controller is refused (``REFUSED``) and disconnected.
SYNC      0x11   lock-step only: let one control period of the emulated world
                 pass (the PLCs scan, the physics steps); replies when done.
BYE       0x12   polite close.
TRUTH     0x20   observer only: simulation truth as JSON, for judging a run;
                 never available to the controller role.
STAGE     0x21   observer only: ``value`` bytes of JSON follow the frame, a
                 command that does to the emulated rig what a person does to
                 the real one (place the receptacle, hang a mass, sight the
                 tool with the theodolites); the reply's ``value`` is the
                 length of the JSON answer that follows it. A refused command
                 answers ``REFUSED`` with the reason as its JSON ``error``.
========  =====  ================================================================

Each READ or WRITE is one VME transfer. ``transact`` sends a batch in one
``send`` and reads the replies, so a tick costs a few round trips, not one per
transfer; the order, and therefore the bus semantics, are unchanged.
"""

from __future__ import annotations

import json
import socket
import struct
from typing import Any, Sequence
from urllib.parse import urlsplit

from .link import READ, WRITE, AddressSpace, Op, Status, VmeError, check_address, check_word, status_name

__all__ = [
    "MAGIC",
    "PROTOCOL_VERSION",
    "OP_READ",
    "OP_WRITE",
    "OP_HELLO",
    "OP_SYNC",
    "OP_BYE",
    "OP_TRUTH",
    "OP_STAGE",
    "ROLE_CONTROLLER",
    "ROLE_OBSERVER",
    "FLAG_LOCKSTEP",
    "REQUEST",
    "REPLY",
    "TcpLink",
    "parse_tcp_url",
]

MAGIC = 0x31454D56  # b"VME1"
PROTOCOL_VERSION = 1
OP_READ = 0x01
OP_WRITE = 0x02
OP_HELLO = 0x10
OP_SYNC = 0x11
OP_BYE = 0x12
OP_TRUTH = 0x20
OP_STAGE = 0x21
ROLE_CONTROLLER = 0
ROLE_OBSERVER = 1
FLAG_LOCKSTEP = 0x01
REQUEST = struct.Struct("<BBHI")
REPLY = struct.Struct("<BBH")


def parse_tcp_url(url: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` -> (host, port); a ValueError names what is wrong."""
    parts = urlsplit(url)
    if parts.scheme != "tcp" or not parts.hostname:
        raise ValueError(f"link URL {url!r}: expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:7600")
    try:
        port = parts.port
    except ValueError:
        port = None
    if port is None or not 0 < port < 65536:
        raise ValueError(f"link URL {url!r}: the port must be a number 1..65535")
    return parts.hostname, port


class TcpLink:
    """The emulator's register map over TCP; ``lockstep`` tells whether :meth:`sync` paces the emulated world."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 7600,
        *,
        timeout_s: float = 0.2,
        sync_timeout_s: float = 10.0,
        connect_timeout_s: float = 2.0,
        role: int = ROLE_CONTROLLER,
    ) -> None:
        self.url = f"tcp://{host}:{port}"
        self.timeout_s = float(timeout_s)
        self.sync_timeout_s = float(sync_timeout_s)
        self.role = role
        self._broken: str | None = None
        try:
            self._sock: socket.socket | None = socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError as exc:
            raise VmeError(Status.DISCONNECTED, f"no VME emulator answers at {self.url} ({exc.strerror or exc}); "
                           f"start one with `autoinsert hw emulate --port {port}`") from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buf = bytearray(4 * 256)
        status, flags, value = self._call(REQUEST.pack(OP_HELLO, role, PROTOCOL_VERSION, MAGIC), 1, connect_timeout_s)[0]
        if status == Status.REFUSED:
            self._close_socket()
            raise VmeError(Status.REFUSED, f"the emulator at {self.url} already has a controller connected "
                           "(it serves one controller at a time)")
        if status != Status.OK:
            self._close_socket()
            raise VmeError(status, f"the emulator at {self.url} refused the connection (status {status})")
        self.lockstep = bool(value & FLAG_LOCKSTEP)

    # -- framing ----------------------------------------------------------------------------
    def _call(self, payload: bytes, n: int, timeout: float) -> list[tuple[int, int, int]]:
        sock = self._sock
        if sock is None or self._broken:
            raise VmeError(Status.DISCONNECTED, f"the VME link to {self.url} is down ({self._broken or 'closed'})")
        need = 4 * n
        if len(self._buf) < need:
            self._buf = bytearray(need)
        view = memoryview(self._buf)
        try:
            sock.settimeout(timeout)
            sock.sendall(payload)
            got = 0
            while got < need:
                k = sock.recv_into(view[got:need])
                if k == 0:
                    raise ConnectionResetError("connection closed by the emulator")
                got += k
        except socket.timeout:
            self._broken = f"no reply within {timeout * 1e3:.0f} ms"
            raise VmeError(Status.TIMEOUT, f"the VME link to {self.url} timed out ({self._broken})") from None
        except OSError as exc:
            self._broken = str(exc.strerror or exc)
            raise VmeError(Status.DISCONNECTED, f"the VME link to {self.url} failed: {self._broken}") from None
        return [REPLY.unpack_from(self._buf, 4 * i) for i in range(n)]

    def transact(self, ops: Sequence[Op]) -> list[int]:
        """Pipelined transfers, in order; the first non-zero status raises :class:`VmeError`."""
        if not ops:
            return []
        frames = []
        for op in ops:
            check_address(op.aspace, op.addr)
            if op.kind == READ:
                frames.append(REQUEST.pack(OP_READ, int(op.aspace), 0, op.addr))
            else:
                frames.append(REQUEST.pack(OP_WRITE, int(op.aspace), check_word(op.value), op.addr))
        replies = self._call(b"".join(frames), len(ops), self.timeout_s)
        for op, (status, _, _) in zip(ops, replies):
            if status != Status.OK:
                kind = "read" if op.kind == READ else "write"
                raise VmeError(status, f"VME {kind} of {AddressSpace(op.aspace).name} 0x{op.addr:X} failed "
                               f"({status_name(status)})", aspace=AddressSpace(op.aspace), addr=op.addr)
        return [r[2] for r in replies]

    def read16(self, aspace: AddressSpace, addr: int) -> int:
        return self.transact([Op(READ, aspace, addr)])[0]

    def write16(self, aspace: AddressSpace, addr: int, value: int) -> None:
        self.transact([Op(WRITE, aspace, addr, value)])

    def sync(self) -> None:
        """Lock-step: one control period of the emulated world passes (returns when it has)."""
        status, _, _ = self._call(REQUEST.pack(OP_SYNC, 0, 0, 0), 1, self.sync_timeout_s)[0]
        if status != Status.OK:
            raise VmeError(status, f"the emulator at {self.url} refused SYNC (status {status})")

    def truth(self) -> dict[str, Any]:
        """Observer role only: the emulator's simulation truth (for judging a run, never for control)."""
        status, _, length = self._call(REQUEST.pack(OP_TRUTH, 0, 0, 0), 1, self.sync_timeout_s)[0]
        if status != Status.OK:
            raise VmeError(status, f"the emulator at {self.url} gives truth to observers only (status {status})")
        return self._json_reply(length)

    def stage(self, command: dict[str, Any]) -> dict[str, Any]:
        """Observer role only: a staging command (see the module docstring); its JSON answer."""
        body = json.dumps(command).encode()
        if len(body) > 0xFFFF:
            raise ValueError("a staging command must be under 64 KiB of JSON")
        status, _, length = self._call(REQUEST.pack(OP_STAGE, 0, len(body), 0) + body, 1, self.sync_timeout_s * 6)[0]
        answer = self._json_reply(length)
        if status != Status.OK:
            raise VmeError(status, f"the emulator at {self.url} refused {command.get('op')!r}: "
                           f"{answer.get('error', 'observers only')}")
        return answer

    def _json_reply(self, length: int) -> dict[str, Any]:
        """The JSON object of ``length`` bytes that follows a TRUTH or STAGE reply; anything else is a
        :class:`VmeError` (and the link is down: the byte stream is no longer in step with the requests)."""
        sock = self._sock
        assert sock is not None
        data = bytearray()
        try:
            while len(data) < length:
                chunk = sock.recv(length - len(data))
                if not chunk:
                    raise ConnectionResetError("connection closed by the emulator")
                data += chunk
        except socket.timeout:
            self._broken = f"no JSON reply within {(sock.gettimeout() or 0) * 1e3:.0f} ms"
            raise VmeError(Status.TIMEOUT, f"the VME link to {self.url} timed out ({self._broken})") from None
        except OSError as exc:
            self._broken = str(exc.strerror or exc)
            raise VmeError(Status.DISCONNECTED, f"the VME link to {self.url} failed: {self._broken}") from None
        try:
            answer = json.loads(data.decode())
        except (UnicodeDecodeError, ValueError, RecursionError):
            answer = None
        if not isinstance(answer, dict):
            self._broken = "a malformed JSON reply"
            raise VmeError(Status.PROTOCOL,
                           f"the emulator at {self.url} sent {length} bytes that are not a JSON object")
        return answer

    def _close_socket(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
            self._sock = None

    def close(self) -> None:
        if self._sock is not None and not self._broken:
            try:
                self._sock.settimeout(0.2)
                self._sock.sendall(REQUEST.pack(OP_BYE, 0, 0, 0))
            except OSError:
                pass
        self._close_socket()

    @property
    def connected(self) -> bool:
        return self._sock is not None and not self._broken

    def __enter__(self) -> "TcpLink":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
