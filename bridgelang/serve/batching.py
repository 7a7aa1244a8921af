"""Batching concurrent requests into one model call, as a GPU policy server must.

Requests from many bench workers arrive one at a time; each model call costs about the same
for one image as for eight. ``Batcher.submit`` queues a request and returns a future; one
thread takes the first waiting request, everything already queued behind it, then waits up to
``max_wait_ms`` for more, up to ``max_batch``, and makes one call of ``fn(list of requests)``,
which returns one result per request (an exception instance for a request that failed alone).
While a call runs, new requests queue, so the next batch is as large as the load makes it.
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from concurrent.futures import Future

_STOP = object()


class Batcher:
    def __init__(self, fn, max_batch: int = 8, max_wait_ms: float = 2.0):
        if int(max_batch) < 1 or float(max_wait_ms) < 0:
            raise ValueError(f"need max_batch >= 1 and max_wait_ms >= 0, got {max_batch}, {max_wait_ms}")
        self.fn, self.max_batch, self.max_wait_s = fn, int(max_batch), float(max_wait_ms) / 1000.0
        self.sizes: collections.Counter = collections.Counter()  # batch size -> model calls
        self._queue: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._loop, name="batcher", daemon=True)
        self._thread.start()

    def submit(self, request) -> Future:
        future: Future = Future()
        self._queue.put((request, future))
        return future

    def close(self) -> None:
        self._queue.put(_STOP)
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while True:
            first = self._queue.get()
            if first is _STOP:
                return
            batch, stop = self._collect(first)
            self._run(batch)
            if stop:
                return

    def _collect(self, first) -> tuple[list, bool]:
        batch, deadline = [first], time.monotonic() + self.max_wait_s
        while len(batch) < self.max_batch:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    item = self._queue.get(timeout=remaining)
                except queue.Empty:
                    break
            if item is _STOP:
                return batch, True
            batch.append(item)
        return batch, False

    def _run(self, batch: list) -> None:
        self.sizes[len(batch)] += 1
        try:
            results = self.fn([request for request, _ in batch])
            if len(results) != len(batch):
                raise RuntimeError(f"the model returned {len(results)} results for a batch of {len(batch)}")
        except Exception as exc:  # noqa: BLE001 - every request of the batch gets the error
            results = [exc] * len(batch)
        for (_, future), result in zip(batch, results):
            if isinstance(result, BaseException):
                future.set_exception(result)
            else:
                future.set_result(result)
