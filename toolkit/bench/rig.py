"""What every test rig of the cell has: a cell, a stand-in server, maybe a fault proxy and a
clock, all closed together, as a context manager."""

from __future__ import annotations

from .faults import UdpFaultProxy
from .server import ItpServer

__all__ = ["Rig"]


class Rig:
    """A cell (``cell``) pointed at a stand-in server (``server``), optionally through a fault
    proxy (``proxy``), on a clock (``clock``): ``close()`` stops them all, and ``with`` does."""

    cell = server = proxy = clock = None

    def _start_link(self, target, *, proxy: dict | None = None, port: int = 0, **server):
        """Start the stand-in server moving ``target`` (and a fault proxy in front of it, with
        ``proxy``'s options) on this rig's clock: the address the cell is to send to."""
        self.server = ItpServer(target, port=port, clock=self.clock.now, **server).start()
        self.proxy = None
        address = self.server.address
        if proxy is not None:
            self.proxy = UdpFaultProxy(self.server.address, clock=self.clock, **proxy).start()
            address = self.proxy.address
        if hasattr(self.clock, "attach"):  # after the proxy: what it sends on is taken in before time moves on
            self.clock.attach(self.server)
        return address

    def close(self) -> None:
        self.cell.close()
        if self.proxy is not None:
            self.proxy.stop()
        self.server.stop()
        if hasattr(self.clock, "close"):
            self.clock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
