"""An S3 store whose connection drops in the middle of a write loses nothing.

A TCP proxy between the client and the moto server closes a connection once it has carried a
number of bytes of a request: once (the write is retried and the object is complete), or every
time (the write fails with a :class:`~fragtrack.errors.StoreError`, no object is visible, and
the same write succeeds when the connection is back).
"""

from __future__ import annotations

import contextlib
import socket
import threading
from urllib.parse import urlparse

import numpy as np
import pytest

from fragtrack.errors import StoreError
from fragtrack.io.store import ArtifactStore


class DroppingProxy:
    """Forward 127.0.0.1:<port> to ``upstream``; close connections after ``limit`` bytes.

    ``drops`` connections are cut (each after ``limit`` bytes from the client); the following
    ones pass. ``cut`` counts the connections cut so far.
    """

    def __init__(self, upstream: str, limit: int, drops: int) -> None:
        parsed = urlparse(upstream)
        self.upstream = (parsed.hostname, parsed.port)
        self.limit, self.drops, self.cut = limit, drops, 0
        self.lock = threading.Lock()
        self.server = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.server.getsockname()[1]}"
        self.closed = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self.closed:
            try:
                client, _ = self.server.accept()
            except OSError:
                return
            upstream = socket.create_connection(self.upstream)
            with self.lock:
                doomed = self.cut < self.drops
                if doomed:
                    self.cut += 1
            limit = self.limit if doomed else None
            threading.Thread(target=self._pump, args=(client, upstream, limit), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, None), daemon=True).start()

    @staticmethod
    def _pump(source: socket.socket, target: socket.socket, limit: int | None) -> None:
        sent = 0
        try:
            while True:
                data = source.recv(65536)
                if not data:
                    break
                if limit is not None and sent + len(data) >= limit:
                    target.sendall(data[: limit - sent])
                    break  # the connection drops mid-request
                target.sendall(data)
                sent += len(data)
        except OSError:
            pass
        finally:
            for end in (source, target):
                with contextlib.suppress(OSError):  # already closed by the other pump
                    end.shutdown(socket.SHUT_RDWR)
                end.close()

    def close(self) -> None:
        self.closed = True
        self.server.close()


def _store(url: str, bucket: str, prefix: str) -> ArtifactStore:
    # Few quick retries: the test is about what a drop does, not about waiting.
    options = {
        "endpoint_url": url,
        "skip_instance_cache": True,
        "config_kwargs": {"retries": {"max_attempts": 2, "mode": "standard"}},
    }
    return ArtifactStore(f"s3://{bucket}/{prefix}", storage_options=options)


@pytest.fixture
def payload() -> bytes:
    return np.random.default_rng(0).bytes(3 * 2**20)


def test_a_connection_dropped_once_mid_write_is_retried_and_the_object_is_whole(
    s3_endpoint, s3_bucket, payload
):
    proxy = DroppingProxy(s3_endpoint, limit=256 * 1024, drops=1)
    try:
        store = _store(proxy.url, s3_bucket, "once")
        digest = store.write_bytes("e/detections.parquet", payload)
        assert proxy.cut == 1  # the first upload was cut
    finally:
        proxy.close()
    direct = _store(s3_endpoint, s3_bucket, "once")
    assert direct.read_bytes("e/detections.parquet") == payload
    assert direct.digest("e/detections.parquet") == digest


def test_a_connection_that_keeps_dropping_fails_cleanly_and_a_rerun_completes(
    s3_endpoint, s3_bucket, payload
):
    proxy = DroppingProxy(s3_endpoint, limit=256 * 1024, drops=10_000)
    try:
        store = _store(proxy.url, s3_bucket, "always")
        with pytest.raises(StoreError, match=r"cannot write 'e/detections.parquet'"):
            store.write_bytes("e/detections.parquet", payload)
        assert proxy.cut >= 2  # retried before giving up
    finally:
        proxy.close()
    direct = _store(s3_endpoint, s3_bucket, "always")
    assert not direct.exists("e/detections.parquet")  # no partial object
    assert direct.list("e") == []
    direct.write_bytes("e/detections.parquet", payload)  # the rerun
    assert direct.read_bytes("e/detections.parquet") == payload
