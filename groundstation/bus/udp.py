"""UDP socket settings shared by every process that receives a stream over UDP."""

from __future__ import annotations

import contextlib
import socket

RCVBUF = 1 << 20
"""Bytes asked for each stream socket's receive queue (Linux's default, 208 KiB, holds only about
a hundred small datagrams: a receiver starved for 0.1 s on a busy machine would lose the rest)."""


def roomy_receive_buffer(sock: socket.socket, size: int = RCVBUF) -> int:
    """Ask for a ``size``-byte receive queue on ``sock`` (the kernel caps it at
    ``net.core.rmem_max``); returns what the socket has. Never raises."""
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
    try:
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    except OSError:
        return 0
