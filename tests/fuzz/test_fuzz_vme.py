"""Fuzzing the VME link's TCP frames on both ends.

- the emulator (``sims.vme_emulator``): the bytes a client sends to a running server, random and mutated
  sessions (HELLO, READ, WRITE, SYNC, TRUTH, STAGE with its JSON, BYE). The server answers every whole request
  in order (its reply frame, and the JSON that TRUTH and STAGE replies carry) or closes, within a bound; its
  threads never die of an exception, and it serves the next client;
- the client (:class:`~autoinsert.robot.vme.tcp.TcpLink`): the replies a fake server sends (random, cut short,
  wrong statuses, JSON lengths that lie, JSON that is not JSON). Every call returns a sane value or raises
  ``VmeError``, within a bound.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import socket
import struct
import threading
import time
from typing import Any

import pytest
from fuzzlib import Fuzz, bounded, mutated_bytes
from hypothesis import given
from hypothesis import strategies as st

from autoinsert.robot.vme.link import READ, WRITE, AddressSpace, Op, Status, VmeError
from autoinsert.robot.vme.tcp import (MAGIC, OP_BYE, OP_HELLO, OP_READ, OP_STAGE, OP_SYNC, OP_TRUTH, OP_WRITE,
                                      PROTOCOL_VERSION, REPLY, REQUEST, ROLE_CONTROLLER, ROLE_OBSERVER, TcpLink)

FRAME = REQUEST.size
_FIRST_HELLO = -2  # the session's opening HELLO (a later one is a request like any other)
CLOSE_WITHIN_S = 5.0


# -------------------------------------------------------------------------------------------- the emulator
class _Emulator:
    """One emulator serving for the whole run (started on first use), and the exceptions its threads raise."""

    def __init__(self) -> None:
        from sims.vme_emulator import running_emulator

        self.thread_errors: list[str] = []
        self._stack = contextlib.ExitStack()
        self.server = self._stack.enter_context(running_emulator())
        previous = threading.excepthook

        def hook(args: threading.ExceptHookArgs) -> None:
            if args.thread is not None and args.thread.name.startswith("vme-emulator"):
                self.thread_errors.append(f"{args.thread.name}: {args.exc_type.__name__}: {args.exc_value}")
            else:
                previous(args)

        threading.excepthook = hook

    def close(self) -> None:
        self._stack.close()


_EMULATOR: list[_Emulator] = []


def emulator() -> _Emulator:
    if not _EMULATOR:
        _EMULATOR.append(_Emulator())
        atexit.register(close_emulator)
    return _EMULATOR[0]


def close_emulator() -> None:
    while _EMULATOR:
        _EMULATOR.pop().close()


@pytest.fixture(scope="module", autouse=True)
def _emulator_for_this_module():
    yield
    close_emulator()


def _frame(op: int, asp: int = 0, value: int = 0, addr: int = 0) -> bytes:
    return REQUEST.pack(op & 0xFF, asp & 0xFF, value & 0xFFFF, addr & 0xFFFFFFFF)


STAGE_COMMANDS = st.one_of(
    st.fixed_dictionaries({"op": st.just("sight")}, optional={"targets": st.sampled_from((1, 3, 2, 0, -1, "3", None,
                                                                                            1e300, [3]))}),
    st.fixed_dictionaries({"op": st.just("hang")}, optional={
        "mass_kg": st.sampled_from((0, 5.0, -1, 1e30, float("nan"), "x", None, [1])),
        "point_tool_m": st.sampled_from(([0, 0, 0.1], [0, 0], [1e300] * 3, "abc", None, [None] * 3, 5))}),
    st.fixed_dictionaries({"op": st.just("grip")}, optional={"payload": st.sampled_from(("plate", "empty", "anvil",
                                                                                         None, 5, ""))}),
    st.fixed_dictionaries({"op": st.just("place")}, optional={
        "clearance_m": st.sampled_from((0.001, -1, 1e9, "x", None, float("inf"))),
        "misalign": st.sampled_from(([0.001, 0, 0, 0, 0, 0], [1] * 6, [0] * 5, "abc", [None] * 6, [1e300] * 6)),
        "seed": st.sampled_from((0, -1, 2 ** 70, 1.5, "x", float("inf"), None))}),
    st.fixed_dictionaries({"op": st.sampled_from(("truth", "", None, 5, "SIGHT"))}),
    st.dictionaries(st.text(max_size=4), st.integers() | st.text(max_size=4), max_size=3),
)
STAGE_BODIES = st.one_of(
    STAGE_COMMANDS.map(lambda c: json.dumps(c).encode()),
    STAGE_COMMANDS.map(lambda c: json.dumps(c).encode()),
    STAGE_COMMANDS.map(lambda c: json.dumps(c).encode()),
    st.sampled_from((b"", b"[]", b"null", b"{", b"\xff\xfe", b"[" * 5000 + b"]" * 5000, b'"x"', b"1e999",
                     b'{"op": "sight"' + b" " * 100)),
    st.binary(max_size=40),
)
ADDRESSES = st.one_of(st.integers(0x700000, 0x703FFF), st.integers(0x1000, 0x1040), st.integers(0, 2 ** 32 - 1),
                      st.sampled_from((0, 1, 0x700001, 0xFFFFFF, 0x1000000)))


@st.composite
def request(draw: st.DrawFn) -> bytes:
    op = draw(st.sampled_from((OP_READ, OP_READ, OP_WRITE, OP_WRITE, OP_SYNC, OP_TRUTH, OP_STAGE, OP_STAGE, OP_STAGE,
                               OP_BYE, OP_HELLO, 0, 0xFF, 0x13)))
    asp = draw(st.sampled_from((1, 2, 0, 3, 255)))
    if op == OP_STAGE:
        body = draw(STAGE_BODIES)
        declared = draw(st.sampled_from((len(body), len(body), 0, len(body) + 5, max(len(body) - 1, 0))))
        return _frame(op, asp, min(declared, 0xFFFF)) + body
    value = draw(st.integers(0, 0xFFFF)) if op == OP_WRITE else draw(st.sampled_from((0, 1, 0xFFFF)))
    return _frame(op, asp, value, draw(ADDRESSES))


@st.composite
def sessions(draw: st.DrawFn) -> bytes:
    """A HELLO (usually a good one) and up to a dozen requests, sometimes mutated as bytes."""
    role = draw(st.sampled_from((ROLE_CONTROLLER, ROLE_OBSERVER, ROLE_OBSERVER, 2)))
    hello = draw(st.sampled_from((_frame(OP_HELLO, role, PROTOCOL_VERSION, MAGIC),) * 4 + (
        _frame(OP_HELLO, role, 2, MAGIC), _frame(OP_HELLO, role, PROTOCOL_VERSION, 0), _frame(OP_READ, 2, 0, 0x700000),
        b"")))
    data = hello + b"".join(draw(st.lists(request(), max_size=12)))
    if draw(st.booleans()):
        data = draw(mutated_bytes(data))
    return data


def client_bytes() -> st.SearchStrategy[bytes]:
    return st.one_of(st.binary(max_size=100), sessions())


def _predict(data: bytes) -> tuple[list[tuple[int, int]], bool]:
    """The replies the server owes ``data`` (as the protocol says: ``(op, role)`` of each answered request, in
    order; op -1: a bad opening frame, -2: the opening HELLO), and whether it ends the session itself (a refused
    HELLO, or BYE)."""
    pos, role, owed = 0, None, []
    while len(data) - pos >= FRAME:
        op, asp, value, addr = REQUEST.unpack_from(data, pos)
        if op == OP_STAGE:
            if len(data) - pos < FRAME + value:
                break
            pos += FRAME + value
            owed.append((op, role))
            continue
        pos += FRAME
        if role is None:
            if op != OP_HELLO or addr != MAGIC or value != PROTOCOL_VERSION or asp not in (0, 1):
                owed.append((-1, -1))
                return owed, True
            role = asp
            owed.append((_FIRST_HELLO, role))
            continue
        if op == OP_BYE:
            return owed, True
        owed.append((op, role))
    return owed, False


def _read_exactly(sock: socket.socket, n: int, deadline: float) -> bytes:
    out = bytearray()
    while len(out) < n:
        sock.settimeout(max(deadline - time.monotonic(), 0.01))
        chunk = sock.recv(n - len(out))
        if not chunk:
            break
        out += chunk
    return bytes(out)


def _json_tail(sock: socket.socket, n: int, deadline: float, what: str) -> Any:
    body = _read_exactly(sock, n, deadline)
    assert len(body) == n, f"{what}: the reply says {n} bytes of JSON follow, {len(body)} came"
    return json.loads(body.decode())


def check_emulator(data: bytes) -> None:
    em = emulator()
    server = em.server
    with bounded(CLOSE_WITHIN_S * 3, "a session with the emulator"):
        t0 = time.monotonic()
        while server.controller_connected:  # the previous session's controller slot must come free
            assert time.monotonic() - t0 < CLOSE_WITHIN_S, "the emulator kept a closed controller's slot"
            time.sleep(0.005)
        errors_before = len(em.thread_errors)
        owed, _ = _predict(data)
        deadline = time.monotonic() + CLOSE_WITHIN_S
        try:
            _session(server, data, owed, deadline)
        except AssertionError as exc:  # say first why the server did not answer, if one of its threads died
            time.sleep(0.05)
            died = em.thread_errors[errors_before:]
            raise AssertionError(f"the emulator's thread died: {died}" if died else str(exc)) from None
        assert em.thread_errors[errors_before:] == [], em.thread_errors[errors_before:]
        # and it still serves: an observer's HELLO is answered
        with TcpLink(server.host, server.port, role=ROLE_OBSERVER, connect_timeout_s=2.0) as link:
            assert isinstance(link.truth(), dict)


def _session(server: Any, data: bytes, owed: list[tuple[int, int]], deadline: float) -> None:
    """Send ``data``, then read and check the replies ``owed`` and the close."""
    with socket.create_connection((server.host, server.port), timeout=2.0) as sock:
        sock.sendall(data)
        sock.shutdown(socket.SHUT_WR)  # all sent: the server answers what it got, then closes
        for i, (op, role) in enumerate(owed):
            head = _read_exactly(sock, REPLY.size, deadline)
            assert len(head) == REPLY.size, f"no reply to request {i} (op 0x{op & 0xFF:02X}) before the close"
            status, _flags, value = REPLY.unpack(head)
            assert status in set(Status), f"reply {i}: status {status} is not a driver status"
            if op == -1:
                assert status == Status.PROTOCOL
            elif op == _FIRST_HELLO:
                assert status in (Status.OK, Status.REFUSED)
                if status == Status.REFUSED:  # a second controller: refused, and the session ends
                    break
            elif op == OP_TRUTH and role == ROLE_OBSERVER:
                assert status == Status.OK
                assert isinstance(_json_tail(sock, value, deadline, "TRUTH"), dict)
            elif op == OP_STAGE:
                answer = _json_tail(sock, value, deadline, "STAGE")
                assert isinstance(answer, dict)
                assert status == Status.OK or (status == Status.REFUSED and "error" in answer)
            elif role != ROLE_CONTROLLER or op not in (OP_READ, OP_WRITE, OP_SYNC):
                assert status == Status.REFUSED
        rest = _read_exactly(sock, 1 << 16, deadline)
        assert rest == b"", f"{len(rest)} bytes beyond the replies owed"
        assert time.monotonic() < deadline, "the emulator did not close the connection in time"


# -------------------------------------------------------------------------------------------- the client
class _FakeServer:
    """A socket that answers each request of one client with scripted bytes, then closes or stays silent."""

    def __init__(self, replies: list[bytes], close: bool) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.replies, self.close_after = replies, close
        self.thread = threading.Thread(target=self._serve, daemon=True, name="fuzz-fake-vme-server")
        self.thread.start()

    def _serve(self) -> None:
        self.sock.settimeout(3.0)
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return
        with conn:
            conn.settimeout(1.0)
            try:
                for reply in self.replies:
                    if not conn.recv(4096):
                        return
                    conn.sendall(reply)
                if not self.close_after:
                    while conn.recv(4096):  # silent until the client gives up and closes
                        pass
            except OSError:
                pass

    def stop(self) -> None:
        self.sock.close()
        self.thread.join(timeout=5.0)


def _reply(status: int, value: int = 0, flags: int = 0) -> bytes:
    return REPLY.pack(status & 0xFF, flags & 0xFF, value & 0xFFFF)


JSON_TAILS = st.sampled_from((b"{}", b'{"t_s": 1.5}', b"[]", b"null", b"{", b"\xff", b"[" * 3000 + b"]" * 3000,
                              b'{"error": "no"}', b'"x"', b"", b"NaN"))


@st.composite
def replies(draw: st.DrawFn, op: str) -> bytes:
    """What the fake server sends back to one request ``op``: right, wrong, cut short or lying about a length."""
    status = draw(st.sampled_from((Status.OK, Status.OK, Status.OK, Status.REFUSED, Status.BUS_ERROR,
                                   Status.PROTOCOL, 9, 255)))
    if op in ("truth", "stage") and draw(st.booleans()):
        tail = draw(JSON_TAILS)
        declared = draw(st.sampled_from((len(tail), len(tail), len(tail) + 3, 0, 0xFFFF)))
        out = _reply(status, declared) + tail
    else:
        out = _reply(status, draw(st.integers(0, 0xFFFF)), draw(st.integers(0, 255)))
    if draw(st.integers(0, 3)) == 0:
        out = draw(mutated_bytes(out) | st.binary(max_size=12))
    return out


CLIENT_OPS = ("read16", "write16", "transact", "sync", "truth", "stage")


@st.composite
def server_scripts(draw: st.DrawFn) -> tuple[str, bytes, bytes, bool]:
    op = draw(st.sampled_from(CLIENT_OPS))
    hello = draw(st.sampled_from((_reply(Status.OK, 1),) * 3 + (_reply(Status.REFUSED), _reply(Status.PROTOCOL),
                                                                _reply(Status.OK, 0, 7))) | replies("hello"))
    return op, hello, draw(replies(op)), draw(st.booleans())


def check_client(case: tuple[str, bytes, bytes, bool]) -> None:
    op, hello, reply, close = case
    server = _FakeServer([hello, reply], close)
    try:
        with bounded(CLOSE_WITHIN_S, f"TcpLink.{op} against a fake server"):
            try:
                role = ROLE_OBSERVER if op in ("truth", "stage") else ROLE_CONTROLLER
                link = TcpLink("127.0.0.1", server.port, timeout_s=0.05, sync_timeout_s=0.1, connect_timeout_s=1.0,
                               role=role)
            except VmeError:
                return
            try:
                if op == "read16":
                    v = link.read16(AddressSpace.A24, 0x700000)
                    assert isinstance(v, int) and 0 <= v <= 0xFFFF
                elif op == "write16":
                    assert link.write16(AddressSpace.A24, 0x700002, 0x1234) is None
                elif op == "transact":
                    vals = link.transact([Op(READ, AddressSpace.A16, 0x1000), Op(WRITE, AddressSpace.A24, 0x700004, 7)])
                    assert len(vals) == 2 and all(isinstance(v, int) for v in vals)
                elif op == "sync":
                    link.sync()
                elif op == "truth":
                    assert isinstance(link.truth(), dict)
                else:
                    assert isinstance(link.stage({"op": "sight", "targets": 1}), dict)
            except VmeError:
                pass
            finally:
                link.close()
    finally:
        server.stop()


FUZZ = [
    Fuzz("VME TCP frames (emulator)", "bytes a client sends", client_bytes, check_emulator),
    Fuzz("VME TCP frames (TcpLink)", "replies a server sends", server_scripts, check_client),
]


@given(client_bytes())
def test_fuzz_emulator_frames(data):
    check_emulator(data)


@given(server_scripts())
def test_fuzz_tcplink_replies(case):
    check_client(case)


def test_a_good_session_is_answered():
    hello = _frame(OP_HELLO, ROLE_OBSERVER, PROTOCOL_VERSION, MAGIC)
    check_emulator(hello + _frame(OP_TRUTH) + _frame(OP_STAGE, 0, 17) + b'{"op": "sight"}  ' + _frame(OP_BYE))
    check_client(("read16", _reply(Status.OK, 1), _reply(Status.OK, 42), True))
    assert struct.calcsize("<BBHI") == FRAME


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
def _stage_session(body: bytes) -> bytes:
    return (_frame(OP_HELLO, ROLE_OBSERVER, PROTOCOL_VERSION, MAGIC) + _frame(OP_STAGE, 0, len(body)) + body
            + _frame(OP_TRUTH))


def test_defect_emulator_stage_nested_json_kills_thread():
    """A STAGE body of JSON nested past the parser's depth killed the connection's thread (RecursionError):
    no reply, not even to the HELLO before it."""
    check_emulator(_stage_session(b"[" * 10000 + b"]" * 10000))


def test_defect_emulator_stage_infinite_seed():
    """``{"op": "place", "seed": Infinity}`` killed the connection's thread (OverflowError from int())."""
    check_emulator(_stage_session(b'{"op": "place", "seed": Infinity}'))


@pytest.mark.parametrize("tail", [b"{", b"\xff\xfe", b"[" * 3000 + b"]" * 3000, b"[1, 2]"],
                         ids=["cut", "not-utf8", "nested", "not-an-object"])
def test_defect_tcplink_bad_json_reply_raises_vme_error(tail):
    """A TRUTH reply whose JSON is cut, not UTF-8, nested too deeply or not an object raised JSONDecodeError,
    UnicodeDecodeError or RecursionError (or gave a list) instead of VmeError."""
    server = _FakeServer([_reply(Status.OK, 1), _reply(Status.OK, len(tail)) + tail], close=True)
    try:
        with TcpLink("127.0.0.1", server.port, role=ROLE_OBSERVER, timeout_s=0.05, sync_timeout_s=0.1) as link:
            with pytest.raises(VmeError) as exc:
                link.truth()
            assert exc.value.status == Status.PROTOCOL and not link.connected
    finally:
        server.stop()


def test_defect_tcplink_json_reply_timeout():
    """A TRUTH reply promising more JSON than comes raised socket.timeout (TimeoutError) instead of VmeError."""
    server = _FakeServer([_reply(Status.OK, 1), _reply(Status.OK, 100) + b"{}"], close=False)
    try:
        with TcpLink("127.0.0.1", server.port, role=ROLE_OBSERVER, timeout_s=0.05, sync_timeout_s=0.1) as link:
            with pytest.raises(VmeError) as exc:
                link.truth()
            assert exc.value.status == Status.TIMEOUT
    finally:
        server.stop()
