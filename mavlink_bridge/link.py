"""MAVLink 2 links: link strings, transports and a message endpoint.

Link strings follow pymavlink's forms, parsed and validated before any socket opens:

``udp:HOST:PORT`` / ``udpin:HOST:PORT``
    Listen on HOST:PORT (port 0 picks a free port); replies go to the first address that sent
    a valid message from the peer system.
``udpout:HOST:PORT``
    Send to HOST:PORT first (the other end listens).
``tcp:HOST:PORT``
    Connect to a TCP server.
``serial:DEVICE:BAUD``
    A serial port, e.g. ``serial:/dev/serial0:921600`` on a Raspberry Pi (needs pyserial).

The dialect is MAVLink 2 ``common``, chosen by importing ``pymavlink.dialects.v20.common``
directly: nothing depends on the ``MAVLINK20`` environment variable.  Transports are our own
thin sockets so that ports, timeouts and foreign traffic are under our control; pymavlink
does the wire format (packing, CRC, parsing).
"""

from __future__ import annotations

import errno
import hashlib
import os
import select
import socket
import struct
import time
from collections import deque
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import dialect  # noqa: F401 - SET_ATTITUDE_TARGET with thrust_body

LINK_FORMS = "udp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or serial:DEVICE:BAUD"


# a hung-up serial device is tried again this often [s]
SERIAL_RETRY_S = 0.25


class LinkError(ValueError):
    """A link string or connection problem; the message says what a valid one looks like."""


@dataclass(frozen=True)
class LinkSpec:
    """A parsed link string."""

    kind: str  # "udpin", "udpout", "tcp", "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_link(text: str) -> LinkSpec:
    """Parse and validate a link string (no I/O)."""
    if not isinstance(text, str) or ":" not in text:
        raise LinkError(f"bad link string {text!r}: expected {LINK_FORMS}")
    scheme, _, rest = text.partition(":")
    scheme = scheme.lower()
    if scheme == "serial":
        device, _, baud = rest.rpartition(":")
        if not device or not baud.isdigit() or int(baud) <= 0:
            raise LinkError(
                f"bad link string {text!r}: expected serial:DEVICE:BAUD, e.g. serial:/dev/serial0:921600"
            )
        return LinkSpec("serial", device=device, baud=int(baud))
    if scheme not in ("udp", "udpin", "udpout", "tcp"):
        raise LinkError(
            f"bad link string {text!r}: unknown scheme {scheme!r}; expected {LINK_FORMS}"
        )
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise LinkError(
            f"bad link string {text!r}: expected {scheme}:HOST:PORT, e.g. {scheme}:127.0.0.1:14550"
        )
    p = int(port)
    listen = scheme in ("udp", "udpin")
    if not (0 <= p <= 65535) or (p == 0 and not listen):
        raise LinkError(
            f"bad link string {text!r}: port must be 1-65535 (0 only for a listening udp link)"
        )
    return LinkSpec("udpin" if listen else scheme, host=host, port=p)


# --- transports -----------------------------------------------------------------------------


class _Udp:
    def __init__(self, spec: LinkSpec) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer: tuple[str, int] | None = None
        try:
            if spec.kind == "udpin":
                self.sock.bind((spec.host, spec.port))
            else:
                self.sock.bind(
                    ("0.0.0.0" if spec.host not in ("127.0.0.1", "localhost") else spec.host, 0)
                )
                self.peer = (socket.gethostbyname(spec.host), spec.port)
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise LinkError(
                    f"{spec}: port {spec.port} is busy (another program listens there); "
                    "choose another port or stop that program"
                ) from exc
            raise LinkError(f"{spec}: cannot open the socket ({exc.strerror})") from exc
        self.sock.setblocking(False)
        # Room for bursts (a flood of stray datagrams must not push out the peer's traffic).
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.listening = spec.kind == "udpin"
        self.datagrams = True

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            return False  # e.g. ECONNREFUSED after an ICMP error: the peer is gone
        return True

    def recv(self) -> list[tuple[bytes, object]]:
        out: list[tuple[bytes, object]] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out
            out.append((data, addr))

    def adopt_peer(self, addr: object) -> None:
        """A listening socket replies to the first address that sent valid peer traffic.

        It keeps that peer: stray datagrams, even well-formed ones, cannot redirect replies.
        """
        if self.listening and self.peer is None and isinstance(addr, tuple):
            self.peer = addr

    def close(self) -> None:
        self.sock.close()


class _Tcp:
    def __init__(self, spec: LinkSpec) -> None:
        try:
            self.sock = socket.create_connection((spec.host, spec.port), timeout=5.0)
        except OSError as exc:
            raise LinkError(
                f"{spec}: cannot connect ({exc}); is a TCP server listening there?"
            ) from exc
        self.sock.setblocking(False)
        self.local_port = int(self.sock.getsockname()[1])
        self.datagrams = False

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendall(data)
        except OSError:
            return False
        return True

    def recv(self) -> list[tuple[bytes, object]]:
        try:
            data = self.sock.recv(65535)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            return []
        return [(data, None)] if data else []

    def adopt_peer(self, addr: object) -> None:
        pass

    def close(self) -> None:
        self.sock.close()


class _Serial:
    """A serial device (a UART, a USB adapter, a pseudo-terminal), opened through pyserial,
    which sets its baud rate and raw mode and locks it against a second user; read and
    written here, without blocking, on its file descriptor.

    A wire without flow control never refuses a byte: when the device's output buffer is
    full (no one reads the other end), the message is dropped and counted, as the UART on the
    other side would have lost it, instead of blocking the sender.  A device whose other end
    has gone (a pseudo-terminal's peer closed, a USB adapter pulled) reads as hung up: it is
    tried again every :data:`SERIAL_RETRY_S` while the process waits on a quiet descriptor,
    so that neither blocking nor busy-looping follows a pulled cable."""

    def __init__(self, spec: LinkSpec) -> None:
        try:
            import serial  # pyserial
        except ImportError as exc:
            raise LinkError("serial links need pyserial: pip install pyserial") from exc
        if not os.path.exists(spec.device):
            raise LinkError(
                f"{spec}: no serial device {spec.device} (on a Raspberry Pi the UART to the "
                'Pixhawk is /dev/serial0 once enabled; the guide, "Fly the real HR01")'
            )
        try:
            self.port = serial.Serial(spec.device, spec.baud, timeout=0, exclusive=True)
        except (OSError, ValueError, serial.SerialException) as exc:
            held = "lock" in str(exc).lower()
            why = f"another process holds {spec.device}" if held else str(exc)
            raise LinkError(f"{spec}: cannot open the serial port ({why})") from exc
        self.fd = int(self.port.fileno())
        self.local_port = 0
        self.datagrams = False
        self.tx_dropped = 0  # messages the device's full output buffer did not take
        self.hung_up = False
        self._retry_at = 0.0
        self._quiet_r, self._quiet_w = os.pipe()  # never readable: select waits its timeout

    def fileno(self) -> int:
        if self.hung_up and time.monotonic() < self._retry_at:
            return self._quiet_r
        return self.fd

    def send(self, data: bytes) -> bool:
        if self.hung_up:
            return False
        try:
            n = os.write(self.fd, data)
        except (BlockingIOError, InterruptedError):
            self.tx_dropped += 1
            return False
        except OSError:
            self._hang_up()
            return False
        if n < len(data):  # the tail is lost, as on the wire: the peer's framing skips it
            self.tx_dropped += 1
            return False
        return True

    def recv(self) -> list[tuple[bytes, object]]:
        if self.hung_up and time.monotonic() < self._retry_at:
            return []
        try:
            # a terminal set for non-blocking reads (VMIN 0) reads b"" when it has nothing:
            # b"" is a hang-up only from a descriptor that said it was readable
            readable = bool(select.select([self.fd], [], [], 0.0)[0])
            data = os.read(self.fd, 4096) if readable else None
        except (BlockingIOError, InterruptedError):
            data = None
        except (OSError, ValueError):
            self._hang_up()
            return []
        if data is None:
            self.hung_up = False
            return []
        if not data:  # readable yet empty: the other end is gone
            self._hang_up()
            return []
        self.hung_up = False
        return [(data, None)]

    def _hang_up(self) -> None:
        self.hung_up = True
        self._retry_at = time.monotonic() + SERIAL_RETRY_S

    def adopt_peer(self, addr: object) -> None:
        pass

    def close(self) -> None:
        self.port.close()
        for fd in (self._quiet_r, self._quiet_w):
            os.close(fd)


def open_transport(spec: LinkSpec) -> _Udp | _Tcp | _Serial:
    if spec.kind in ("udpin", "udpout"):
        return _Udp(spec)
    if spec.kind == "tcp":
        return _Tcp(spec)
    return _Serial(spec)


# --- endpoint -------------------------------------------------------------------------------


class _Sink:
    """File-like object pymavlink packs into; we send what it collected."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def write(self, data: bytes) -> None:
        self.buf += data


@dataclass
class LinkStats:
    """What an endpoint received, sent and dropped."""

    received: int = 0
    sent: int = 0
    bad_data: int = 0
    foreign: int = 0  # from a system this endpoint does not accept (or dropped by its owner)
    bad_signature: int = 0  # unsigned or badly signed while signing is on
    bytes_sent: int = 0
    bytes_received: int = 0
    uart_dropped: int = 0  # messages a full UART buffer dropped (--baud emulation)
    seq_lost: int = 0  # messages the peers' sequence numbers say did not arrive
    # datagrams from an address other than the peer's dropped unread, past the strangers'
    # budget (:class:`StrangerBudget`), and by the first frame's message id
    shed: int = 0
    shed_by_id: dict[int, int] = field(default_factory=dict)
    by_type: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "received": self.received,
            "sent": self.sent,
            "bad_data": self.bad_data,
            "foreign": self.foreign,
            "bad_signature": self.bad_signature,
            "bytes_sent": self.bytes_sent,
            "bytes_received": self.bytes_received,
            "uart_dropped": self.uart_dropped,
            "seq_lost": self.seq_lost,
            "shed": self.shed,
            "shed_by_id": {str(k): v for k, v in sorted(self.shed_by_id.items())},
        }


# What datagrams from strangers (any address but the peer's) may cost a UDP endpoint: at most
# this many parsed a second, in bursts of at most this many.  Parsing a frame in pymavlink
# takes ~25 us here (bench/bench_flood.py), so the budget holds a flood's parsing under 5 % of
# one core, whatever its rate: the peer's frames are read first and always, the strangers'
# past the budget are dropped unread and counted (LinkStats.shed), as a UART's rate cap and
# PX4's own receive thread keep a Pixhawk's flight loop apart from a flood.
STRANGER_RATE_HZ = 2000.0
STRANGER_BURST = 400


class StrangerBudget:
    """A token bucket: ``take(n, now)`` says how many of ``n`` strangers' datagrams to read."""

    def __init__(self, rate_hz: float = STRANGER_RATE_HZ, burst: int = STRANGER_BURST) -> None:
        if rate_hz <= 0 or burst < 1:
            raise LinkError(f"a stranger budget needs a positive rate and burst: {rate_hz}, {burst}")
        self.rate_hz, self.burst = float(rate_hz), int(burst)
        self.tokens = float(burst)
        self.t: float | None = None

    def take(self, n: int, now: float) -> int:
        if self.t is not None:
            self.tokens = min(float(self.burst), self.tokens + (now - self.t) * self.rate_hz)
        self.t = now
        k = min(n, int(self.tokens))
        self.tokens -= k
        return k


def first_message_id(data: bytes) -> int:
    """The message id of a datagram's first MAVLink frame from its header alone (-1: none)."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return -1


class Uart:
    """One direction of an ``baud``-baud 8N1 serial line without flow control.

    Ten bits a byte: bytes leave at ``baud / 10`` per second through a FIFO of
    ``buffer_bytes`` (NuttX's default serial TX buffer on a Pixhawk is of this size); a
    message that does not fit is dropped whole, as the MAVLink module does when the buffer
    is full.  :meth:`offer` says when the message's last byte is out, or None when dropped.
    """

    def __init__(self, baud: int, buffer_bytes: int = 1500) -> None:
        if baud <= 0:
            raise LinkError(f"baud must be positive, got {baud}")
        self.bytes_per_s = baud / 10.0
        self.buffer_bytes = buffer_bytes
        self.free_at = 0.0
        self.dropped = 0

    def backlog_bytes(self, now: float) -> float:
        return max(0.0, self.free_at - now) * self.bytes_per_s

    def offer(self, n: int, now: float) -> float | None:
        if self.backlog_bytes(now) + n > self.buffer_bytes:
            self.dropped += 1
            return None
        self.free_at = max(now, self.free_at) + n / self.bytes_per_s
        return self.free_at


SIGNING_KEY_HELP = (
    "a signing key file holds 32 raw bytes, 64 hex digits, or a passphrase (whose SHA-256 is "
    "the key, as MAVProxy's `signing setup PASSPHRASE` makes it)"
)


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key in ``path`` (see :data:`SIGNING_KEY_HELP`)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise LinkError(f"cannot read the signing key {p}: {exc.strerror}") from exc
    if len(raw) == 32:
        return raw
    text = raw.decode("utf-8", errors="replace").strip()
    if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    if not text:
        raise LinkError(f"the signing key {p} is empty; {SIGNING_KEY_HELP}")
    return hashlib.sha256(text.encode("utf-8")).digest()


def wait_any(objs: list[Any], timeout_s: float, spin_s: float = 0.0) -> list[Any]:
    """The readable ones of ``objs`` (sockets, endpoints) within ``timeout_s``.

    With ``spin_s`` > 0 it first polls for up to ``spin_s``, yielding the CPU between polls
    (``sched_yield``), then blocks in ``select`` for the rest.  Two processes that take turns
    (lockstep) each otherwise fall asleep at every turn and wake on a cold core: on this
    project's 2-core machine a bare UDP ping-pong with ~90 µs of Python on each side costs
    ~490 µs a turn with ``select`` and ~200 µs polling, and the yield keeps it so when more
    processes than cores share the machine (a pure busy-wait then takes ~3.8 ms).
    """
    timeout_s = max(0.0, timeout_s)
    if spin_s > 0.0 and timeout_s > 0.0:
        end = time.perf_counter() + min(spin_s, timeout_s)
        while True:
            ready, _, _ = select.select(objs, [], [], 0.0)
            if ready:
                return ready
            if time.perf_counter() >= end:
                break
            os.sched_yield()
        timeout_s = max(0.0, timeout_s - spin_s)
    ready, _, _ = select.select(objs, [], [], timeout_s)
    return ready


class MavEndpoint:
    """A MAVLink 2 endpoint over one transport.

    The constructor does no I/O; :meth:`open` binds or connects.  Messages from a system not
    in ``peer_systems`` (None: any system) are dropped and counted, as are bytes that do not
    parse.  Every message sent carries the next sequence number (pymavlink's
    ``MAVLink.send``), so receivers can count loss.  With ``signing_key`` every message sent
    is signed and every message received must be signed with the same key: the others are
    dropped and counted (``bad_signature``).  With ``tlog`` every message in and out is
    written with an 8-byte big-endian microsecond timestamp, the format pymavlink's
    ``mavlogdump.py`` reads.
    """

    def __init__(
        self,
        link: str | LinkSpec,
        system: int,
        component: int,
        peer_systems: Collection[int] | None = (1,),
        tlog: str | Path | None = None,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
        baud: int | None = None,
    ) -> None:
        self.spec = link if isinstance(link, LinkSpec) else parse_link(link)
        self.system, self.component = system, component
        self.peer_systems = None if peer_systems is None else frozenset(peer_systems)
        self.tlog_path = Path(tlog) if tlog else None
        self.stats = LinkStats()
        self._last_seq: dict[tuple[int, int], int] = {}  # per sender: its last sequence number
        self._transport: _Udp | _Tcp | _Serial | None = None
        self._sink = _Sink()
        self._mav = mavlink2.MAVLink(self._sink, srcSystem=system, srcComponent=component)
        self._mav.robust_parsing = True
        # > 0: wait for a message by polling (and yielding the CPU) this long before blocking
        # (see wait_any); set by the lockstep loops, where the two processes take turns
        self.spin_s = 0.0
        if signing_key is not None:
            if len(signing_key) != 32:
                raise LinkError(f"a MAVLink 2 signing key has 32 bytes, got {len(signing_key)}")
            sig = self._mav.signing
            sig.secret_key = signing_key
            sig.sign_outgoing = True
            sig.link_id = signing_link_id
            sig.timestamp = int(
                (max(time.time(), 1420070400) - 1420070400) * 1e5
            )  # 10 us since 2015
        self.signed = signing_key is not None
        self._tlog: BinaryIO | None = None
        self.strangers = StrangerBudget()
        # --baud: both directions pass through a UART model; messages wait for their bytes
        self.uart = (Uart(baud), Uart(baud)) if baud else None
        self._tx_wait: deque[tuple[float, bytes]] = deque()
        self.last_delivery = 0.0  # when the UART finishes the last message offered to it
        self._rx_wait: deque[tuple[float, Any]] = deque()
        # records written to the .tlog only (never sent): a component of their own with its
        # own sequence numbers, so the traffic's numbering keeps no gap
        self._log_mav = mavlink2.MAVLink(_Sink(), srcSystem=system, srcComponent=LOG_COMPONENT)

    # --- lifecycle ------------------------------------------------------------------------

    def open(self) -> MavEndpoint:
        self._transport = open_transport(self.spec)
        if self.tlog_path is not None:
            self.tlog_path.parent.mkdir(parents=True, exist_ok=True)
            self._tlog = self.tlog_path.open("wb")
        return self

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> MavEndpoint:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def local_port(self) -> int:
        assert self._transport is not None, "open() first"
        return int(self._transport.local_port)

    @property
    def has_peer(self) -> bool:
        t = self._transport
        return t is not None and (not isinstance(t, _Udp) or t.peer is not None)

    # --- traffic --------------------------------------------------------------------------

    def _log(self, data: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + data)

    @property
    def logging(self) -> bool:
        """Whether a .tlog is being written (so :meth:`log_only` records are worth building)."""
        return self._tlog is not None

    def log_only(self, msg: Any) -> None:
        """Write ``msg`` to the .tlog without sending it (from component :data:`LOG_COMPONENT`):
        what this end computed and a replay needs, at no cost to the link."""
        if self._tlog is None:
            return
        self._log(bytes(msg.pack(self._log_mav)))
        self._log_mav.seq = (self._log_mav.seq + 1) % 256

    def send(self, msg: Any) -> bool:
        """Pack and send one message; False when there is no peer yet or the send failed."""
        assert self._transport is not None, "open() first"
        data = bytes(msg.pack(self._mav))  # with the current sequence number (signed if signing)
        if self.uart is not None:
            return self._uart_send(data)
        ok = self._transport.send(data)
        if ok:
            # Numbered per message sent, as pymavlink's MAVLink.send does; a message that never
            # left (no peer yet) does not use up a number, so receivers and the .tlog see no gap.
            self._mav.seq = (self._mav.seq + 1) % 256
            self.stats.sent += 1
            self.stats.bytes_sent += len(data)
            self._log(data)
        return ok

    def _uart_send(self, data: bytes) -> bool:
        assert self.uart is not None
        now = time.monotonic()
        self._mav.seq = (self._mav.seq + 1) % 256  # numbered when written to the UART
        done = self.uart[0].offer(len(data), now)
        if done is None:
            self.stats.uart_dropped += 1
            return False
        self._tx_wait.append((done, data))
        self.last_delivery = done
        self.service(now)
        return True

    def service(self, now: float | None = None) -> None:
        """Send what the UART has finished transmitting (call often; poll calls it)."""
        if not self._tx_wait:
            return
        now = time.monotonic() if now is None else now
        assert self._transport is not None
        while self._tx_wait and self._tx_wait[0][0] <= now:
            _, data = self._tx_wait.popleft()
            if self._transport.send(data):
                self.stats.sent += 1
                self.stats.bytes_sent += len(data)
                self._log(data)

    def next_due(self) -> float | None:
        """When the UART emulation next has something to deliver (None: nothing waits)."""
        times = [q[0][0] for q in (self._tx_wait, self._rx_wait) if q]
        return min(times) if times else None

    def skip_sequence(self) -> None:
        """Use up one sequence number without sending (a message "lost on the way")."""
        self._mav.seq = (self._mav.seq + 1) % 256

    def fileno(self) -> int:
        assert self._transport is not None, "open() first"
        return self._transport.fileno()

    def wait_readable(self, timeout_s: float) -> bool:
        assert self._transport is not None, "open() first"
        return bool(wait_any([self._transport], timeout_s, self.spin_s))

    def poll(self, timeout_s: float = 0.0) -> list[Any]:
        """Messages from the peer system that arrived within ``timeout_s`` (0: no waiting)."""
        assert self._transport is not None, "open() first"
        if self.uart is not None:
            return self._uart_poll(timeout_s)
        if timeout_s > 0.0 and not self.wait_readable(timeout_s):
            return []
        return self._receive()

    def _uart_poll(self, timeout_s: float) -> list[Any]:
        """Received messages wait until the emulated UART has carried their bytes."""
        assert self.uart is not None
        now = time.monotonic()
        due = self.next_due()
        if due is not None:
            timeout_s = min(timeout_s, max(0.0, due - now))
        if timeout_s > 0.0:
            self.wait_readable(timeout_s)
        now = time.monotonic()
        for msg in self._receive():
            done = self.uart[1].offer(len(msg.get_msgbuf()), now)
            if done is None:
                self.stats.uart_dropped += 1
            else:
                self._rx_wait.append((done, msg))
        self.service(now)
        out = []
        while self._rx_wait and self._rx_wait[0][0] <= now:
            out.append(self._rx_wait.popleft()[1])
        return out

    def _triage(self, chunks: list[tuple[bytes, object]]) -> list[tuple[bytes, object]]:
        """The peer's datagrams first, in order, then the strangers' the budget allows; the
        rest dropped unread and counted by message id."""
        peer = getattr(self._transport, "peer", None)
        own = [c for c in chunks if c[1] == peer]
        if len(own) == len(chunks):
            return chunks
        strangers = [c for c in chunks if c[1] != peer]
        k = self.strangers.take(len(strangers), time.monotonic())
        for data, _ in strangers[k:]:
            self.stats.shed += 1
            mid = first_message_id(data)
            self.stats.shed_by_id[mid] = self.stats.shed_by_id.get(mid, 0) + 1
        return own + strangers[:k]

    def _receive(self) -> list[Any]:
        assert self._transport is not None
        out = []
        datagrams = self._transport.datagrams
        chunks = self._transport.recv()
        if datagrams and chunks:
            chunks = self._triage(chunks)
        for chunk, addr in chunks:
            if datagrams:
                # A datagram holds whole frames: never let a bad one swallow the next.
                self._mav.buf = bytearray()
                self._mav.buf_index = 0
            try:
                msgs = self._mav.parse_buffer(chunk) or []
            except Exception:  # pymavlink raises on some malformed frames even when robust
                self.stats.bad_data += 1
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    if self.signed and "signature" in str(getattr(msg, "reason", "")):
                        self.stats.bad_signature += 1
                    else:
                        self.stats.bad_data += 1
                    continue
                if self.peer_systems is not None and msg.get_srcSystem() not in self.peer_systems:
                    self.stats.foreign += 1
                    continue
                self.stats.received += 1
                self.stats.bytes_received += len(msg.get_msgbuf())
                key = (msg.get_srcSystem(), msg.get_srcComponent())
                last = self._last_seq.get(key)
                if last is not None:
                    self.stats.seq_lost += (msg.get_seq() - last - 1) % 256
                self._last_seq[key] = msg.get_seq()
                self._transport.adopt_peer(addr)
                self._log(msg.get_msgbuf())
                out.append(msg)
            if not msgs and chunk:
                self.stats.bad_data += 1
        return out

    @property
    def sequence(self) -> int:
        """The sequence number the next message sent will carry."""
        return int(self._mav.seq)


# the component id of records an endpoint writes to its .tlog only (MAV_COMP_ID_ONBOARD_COMPUTER2)
LOG_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER2


def read_tlog(path: str | Path) -> list[tuple[float, Any]]:
    """(unix time [s], message) of every message in a .tlog this package wrote.

    Parsed with this package's dialect (so SET_ATTITUDE_TARGET keeps ``thrust_body``, which
    pymavlink's own ``mavutil`` readers would drop); records that do not parse are skipped.
    """
    data = Path(path).read_bytes()
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    out: list[tuple[float, Any]] = []
    i = 0
    while i + 8 < len(data):
        (t_us,) = struct.unpack(">Q", data[i : i + 8])
        i += 8
        start = data[i]
        if start == 0xFD and i + 3 <= len(data):
            n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif start == 0xFE and i + 2 <= len(data):
            n = 8 + data[i + 1]
        else:
            i += 1
            continue
        frame, i = data[i : i + n], i + n
        try:
            msgs = mav.parse_buffer(frame) or []
        except Exception:  # noqa: BLE001 - a damaged record is skipped
            mav.buf, mav.buf_index = bytearray(), 0
            continue
        out += [(t_us * 1e-6, m) for m in msgs if m.get_type() != "BAD_DATA"]
    return out


def free_udp_port(host: str = "127.0.0.1") -> int:
    """An ephemeral port that was free a moment ago (tests only; prefer port 0 where possible)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])
