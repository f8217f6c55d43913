"""A TCP relay on loopback that a test can freeze: a network partition without touching the peers.

Frozen, it stops reading from either side (the bytes wait in the kernel's buffers, nothing is
lost or reordered) and holds every new connection unanswered, so each end sees silence, not a
closed connection: exactly what a cut cable or a dead switch shows a Zenoh session, which then
ends only when its lease runs out. Thawed, it forwards again; connections the ends gave up on in
the meantime are closed by them, and new ones pass.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class FreezableRelay:
    """Listens on 127.0.0.1:``listen_port`` and relays each connection to 127.0.0.1:``target_port``."""

    def __init__(self, listen_port: int, target_port: int) -> None:
        self.listen_port, self.target_port = listen_port, target_port
        self._loop = asyncio.new_event_loop()
        self._flowing: asyncio.Event | None = None
        self._server: asyncio.base_events.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"relay {listen_port}", daemon=True)

    def start(self) -> None:
        self._thread.start()
        if not self._ready.wait(5.0):
            raise RuntimeError(f"relay on {self.listen_port} did not start")

    def freeze(self) -> None:
        self._loop.call_soon_threadsafe(self._set_flowing, False)

    def thaw(self) -> None:
        self._loop.call_soon_threadsafe(self._set_flowing, True)

    def stop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5.0)

    def _set_flowing(self, flowing: bool) -> None:
        assert self._flowing is not None
        if flowing:
            self._flowing.set()
        else:
            self._flowing.clear()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._flowing = asyncio.Event()
        self._flowing.set()
        self._server = self._loop.run_until_complete(asyncio.start_server(self._serve, "127.0.0.1", self.listen_port))
        self._ready.set()
        try:
            self._loop.run_forever()
        finally:
            self._server.close()
            for writer in self._writers:
                writer.close()
            self._loop.run_until_complete(asyncio.sleep(0))
            self._loop.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        assert self._flowing is not None
        self._writers.add(writer)
        await self._flowing.wait()
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target_port)
        except OSError:
            writer.close()
            return
        self._writers.add(up_writer)
        await asyncio.gather(self._pump(reader, up_writer), self._pump(up_reader, writer))

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        assert self._flowing is not None
        with contextlib.suppress(ConnectionError):
            while True:
                await self._flowing.wait()
                data = await reader.read(65536)
                if not data:
                    break
                await self._flowing.wait()  # frozen while reading: hold what was read
                writer.write(data)
                await writer.drain()
        writer.close()


@contextmanager
def relay(listen_port: int, target_port: int) -> Iterator[FreezableRelay]:
    """A started relay, stopped on the way out."""
    r = FreezableRelay(listen_port, target_port)
    r.start()
    try:
        yield r
    finally:
        r.stop()
