"""A UDP sender that never blocks the tracking: datagrams that cannot go are counted."""
from __future__ import annotations

import socket

#: largest datagram sent (bytes); larger ones are refused before sending
MAX_DATAGRAM = 8192


class UdpSender:
    """Datagrams to ``(host, port)``; ``sent`` and ``failed`` count them."""

    def __init__(self, host: str, port: int):
        self.address = (host, int(port))
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sent = self.failed = 0

    def send(self, data: bytes) -> bool:
        if len(data) > MAX_DATAGRAM:
            raise ValueError(f"datagram of {len(data)} bytes is over {MAX_DATAGRAM}")
        try:
            self.sock.sendto(data, self.address)
        except OSError:            # no receiver yet (ICMP refused), buffer full: the next frame goes anyway
            self.failed += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self.sock.close()
