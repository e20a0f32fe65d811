"""A python-can Bus speaking cannelloni version-2 datagrams on a unicast loopback UDP socket.

python-can's own UDP interface is multicast, so this small Bus subclass carries the framing of
docs/design.md §5 instead: header u8 version 2, u8 op 0 (data), u8 sequence, u16 BE frame count;
per frame u32 BE SocketCAN id word (EFF/RTR/ERR flags), u8 length (0x80 = CAN FD), data.
"""

import socket
import struct
import time
from collections import deque

import can

EFF_FLAG = 0x80000000
RTR_FLAG = 0x40000000
ERR_FLAG = 0x20000000


def encode_datagram(sequence, messages):
    """One cannelloni v2 datagram carrying `messages` (classic CAN only)."""
    out = bytearray(struct.pack(">BBBH", 2, 0, sequence & 0xFF, len(messages)))
    for m in messages:
        word = m.arbitration_id | (EFF_FLAG if m.is_extended_id else 0)
        if m.is_remote_frame:
            word |= RTR_FLAG
        if m.is_error_frame:
            word |= ERR_FLAG
        out += struct.pack(">IB", word, m.dlc)
        if not m.is_remote_frame:
            out += bytes(m.data[: m.dlc])
    return bytes(out)


def decode_datagram(data):
    """The sequence number and the messages of one datagram; ValueError if malformed."""
    if len(data) < 5:
        raise ValueError("short header")
    version, op, sequence, count = struct.unpack(">BBBH", data[:5])
    if version != 2 or op != 0:
        raise ValueError(f"version {version} op {op}")
    pos, messages = 5, []
    for _ in range(count):
        word, length = struct.unpack(">IB", data[pos : pos + 5])
        pos += 5
        if length & 0x80:
            raise ValueError("CAN FD frame")
        remote = bool(word & RTR_FLAG) and not word & ERR_FLAG
        carried = 0 if remote else length
        payload = data[pos : pos + carried]
        if len(payload) != carried or length > 8:
            raise ValueError("truncated frame")
        pos += carried
        extended = bool(word & EFF_FLAG)
        messages.append(
            can.Message(
                timestamp=time.time(),
                arbitration_id=word & (0x1FFFFFFF if extended else 0x7FF),
                is_extended_id=extended,
                is_remote_frame=remote,
                is_error_frame=bool(word & ERR_FLAG),
                dlc=length,
                data=payload,
            )
        )
    if pos != len(data):
        raise ValueError("trailing bytes")
    return sequence, messages


class CannelloniBus(can.BusABC):
    """python-can Bus over cannelloni/UDP between 127.0.0.1:local_port and 127.0.0.1:remote_port."""

    def __init__(self, channel="127.0.0.1", local_port=0, remote_port=0, **kwargs):
        if channel not in ("127.0.0.1", "localhost"):
            raise ValueError("loopback only")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", local_port))
        self._remote = ("127.0.0.1", remote_port)
        self._sequence = 0
        self._pending = deque()
        self.malformed = 0
        self.channel_info = f"cannelloni/UDP {self._sock.getsockname()} -> {self._remote}"
        super().__init__(channel=channel, **kwargs)

    def send(self, msg, timeout=None):
        self.send_batch([msg])

    def send_batch(self, messages):
        """Several frames in one datagram, as cannelloni batches them."""
        if not messages:
            return
        try:
            self._sock.sendto(encode_datagram(self._sequence, messages), self._remote)
        except ConnectionRefusedError:
            pass  # nobody listening yet: like an unacknowledged frame, it is lost
        self._sequence = (self._sequence + 1) & 0xFF

    def _recv_internal(self, timeout):
        if self._pending:
            return self._pending.popleft(), False
        self._sock.settimeout(timeout)
        try:
            data, addr = self._sock.recvfrom(2048)
        except (socket.timeout, BlockingIOError, ConnectionRefusedError):
            return None, False
        if addr != self._remote:
            return None, False
        try:
            _, messages = decode_datagram(data)
        except (ValueError, struct.error):
            self.malformed += 1
            return None, False
        self._pending.extend(messages)
        return (self._pending.popleft(), False) if self._pending else (None, False)

    def shutdown(self):
        super().shutdown()
        self._sock.close()
