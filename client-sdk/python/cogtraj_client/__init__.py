"""Python clients of the cogtraj server (schema version 1, see docs/wire-format.md).

- ``RemoteSubscriber``: prediction sets over zenoh, decoded into numpy arrays; the metrics query.
- ``PerceptionPublisher``: agent frames into the server's iceoryx2 service from Python.
- ``PlannerSubscriber``: prediction sets read in place from shared memory.
- ``wire``: the byte layouts as numpy dtypes and ctypes structures, and the zenoh decoder.
"""

from .wire import (
    AGENT_CAPACITY,
    FUTURE_STEPS,
    MAX_MODES,
    SCHEMA_VERSION,
    DecodeError,
    PredictionSet,
    decode_prediction_set,
)
from .remote import RemoteSubscriber
from .local import PerceptionPublisher, PlannerSubscriber

__all__ = [
    "AGENT_CAPACITY",
    "FUTURE_STEPS",
    "MAX_MODES",
    "SCHEMA_VERSION",
    "DecodeError",
    "PredictionSet",
    "decode_prediction_set",
    "RemoteSubscriber",
    "PerceptionPublisher",
    "PlannerSubscriber",
]
