"""The remote side: prediction sets over zenoh, decoded into numpy, and the metrics query."""

import json
import queue
from typing import Optional

import zenoh

from .wire import PredictionSet, decode_prediction_set


def _config(connect: list, listen: list, mode: str) -> "zenoh.Config":
    """A session configured like the Rust SDK's: explicit endpoints, multicast scouting off."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


class RemoteSubscriber:
    """Subscribes to ``cogtraj/<namespace>/predictions`` and decodes each set with numpy.

    ``connect`` are zenoh endpoints such as ``"tcp/127.0.0.1:7447"`` (the server's listen
    endpoint, or a router's). Sets arrive on zenoh's thread and wait in a queue until
    ``recv``; payloads that are not sets of this schema version are counted in ``refused`` and
    dropped, never raised at the caller's loop."""

    def __init__(self, namespace: str, connect: list, listen: Optional[list] = None, mode: str = "peer"):
        self.key = f"cogtraj/{namespace}/predictions"
        self.metrics_key = f"cogtraj/{namespace}/metrics"
        self.refused = 0
        self._queue: "queue.Queue[bytes]" = queue.Queue()
        self.session = zenoh.open(_config(list(connect), list(listen or []), mode))
        self._subscriber = self.session.declare_subscriber(self.key, lambda s: self._queue.put(s.payload.to_bytes()))

    def recv(self, timeout: float = 1.0) -> Optional[PredictionSet]:
        """The next set, or ``None`` after ``timeout`` seconds."""
        while True:
            try:
                payload = self._queue.get(timeout=timeout)
            except queue.Empty:
                return None
            try:
                return decode_prediction_set(payload)
            except ValueError:
                self.refused += 1

    def metrics(self, timeout: float = 2.0) -> dict:
        """The server's metrics report (JSON, see docs/wire-format.md); raises ``TimeoutError``
        when no server answers."""
        for reply in self.session.get(self.metrics_key, timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        raise TimeoutError(f"no server answered on {self.metrics_key} within {timeout} s")

    def close(self) -> None:
        self._subscriber.undeclare()
        self.session.close()

    def __enter__(self) -> "RemoteSubscriber":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
