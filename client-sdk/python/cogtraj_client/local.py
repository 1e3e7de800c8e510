"""The local side, on the iceoryx2 bindings: a perception publisher that writes ``AgentFrame``s
in place in the server's shared memory, and a planner subscriber that reads prediction sets in
place (numpy views, no copy). Both join a service as it exists, whatever limits its creator chose,
and create it with the default limits of docs/wire-format.md ("Service settings") when it does not
exist yet, so it does not matter whether they or the server start first."""

import ctypes
import time
from typing import Optional, Sequence

import iceoryx2 as iox2
import numpy as np

from .wire import (
    AGENT_CAPACITY,
    AGENT_STATE,
    PREDICTION_HEADER,
    TARGET_PREDICTION,
    AgentFrame,
    PredictionHeader,
    PredictionSet,
    TargetPrediction,
)

# The limits a service is created with when a Python client starts first: the defaults of the
# server's `[limits]` configuration (docs/wire-format.md, "Service settings").
FRAME_BUFFER = 32
PLANNER_BUFFER = 16
PERCEPTION_PUBLISHERS = 8
SUBSCRIBERS = 8
MAX_NODES = PERCEPTION_PUBLISHERS + SUBSCRIBERS + 1
_AGENTS_AT = AgentFrame.agents.offset

iox2.set_log_level_from_env_or(iox2.LogLevel.Error)


def _node(role: str):
    return iox2.NodeBuilder.new().name(iox2.NodeName.new(role)).create(iox2.ServiceType.Ipc)


def _join(builder, configure):
    """Opens the service ``builder()`` names as it is, or creates it with ``configure(builder())``
    when it does not exist yet (retrying as an opener when another process wins the race)."""
    for _ in range(3):
        try:
            return builder().open()
        except Exception:  # the bindings raise one exception type per builder; it may not exist yet
            pass
        try:
            return configure(builder()).create()
        except Exception:  # created by someone else meanwhile: open it
            continue
    return builder().open()


def _event(node, name: str):
    return _join(
        lambda: node.service_builder(iox2.ServiceName.new(name)).event(),
        lambda b: b.max_notifiers(PERCEPTION_PUBLISHERS).max_listeners(SUBSCRIBERS).max_nodes(MAX_NODES),
    )


def now_ns() -> int:
    """Nanoseconds since the UNIX epoch: the clock of frame timestamps."""
    return time.time_ns()


class PerceptionPublisher:
    """Publishes the agent frames of one perception stream into ``cogtraj/<namespace>/agents``."""

    def __init__(self, namespace: str, stream_id: int = 0):
        self.service_name = f"cogtraj/{namespace}/agents"
        self.stream_id = stream_id
        self.sequence = 0
        self._node = _node("cogtraj-perception-py")
        service = _join(
            lambda: self._node.service_builder(iox2.ServiceName.new(self.service_name)).publish_subscribe(AgentFrame),
            lambda b: b.enable_safe_overflow(True)
            .subscriber_max_buffer_size(FRAME_BUFFER)
            .history_size(0)
            .max_publishers(PERCEPTION_PUBLISHERS)
            .max_subscribers(SUBSCRIBERS)
            .max_nodes(MAX_NODES),
        )
        self._publisher = service.publisher_builder().create()
        self._notifier = _event(self._node, self.service_name).notifier_builder().create()

    def send(self, agents: np.ndarray, targets: Optional[Sequence[int]] = None, timestamp_ns: Optional[int] = None) -> int:
        """Writes one frame in place in shared memory and sends it; returns its sequence.

        ``agents`` is a structured array of ``wire.AGENT_STATE`` (at most 256); ``targets`` the
        ids to predict (``None``: every agent)."""
        if len(agents) > AGENT_CAPACITY or (targets is not None and len(targets) > AGENT_CAPACITY):
            raise ValueError(f"a frame holds at most {AGENT_CAPACITY} agents and targets")
        sample = self._publisher.loan_uninit()
        frame = sample.payload().contents
        ctypes.memset(ctypes.addressof(frame), 0, ctypes.sizeof(AgentFrame))
        frame.stream_id = self.stream_id
        frame.agent_count = len(agents)
        frame.sequence = self.sequence
        frame.timestamp_ns = now_ns() if timestamp_ns is None else timestamp_ns
        if targets is not None:
            frame.target_mode = 1
            frame.target_count = len(targets)
            for k, t in enumerate(targets):
                frame.targets[k] = int(t)
        view = (ctypes.c_uint8 * (AGENT_STATE.itemsize * AGENT_CAPACITY)).from_address(ctypes.addressof(frame) + _AGENTS_AT)
        np.frombuffer(view, dtype=AGENT_STATE)[: len(agents)] = agents.astype(AGENT_STATE, copy=False)
        sample.assume_init().send()
        self._notifier.notify()
        self.sequence += 1
        return self.sequence - 1


class PlannerSubscriber:
    """Reads prediction sets from ``cogtraj/<namespace>/predictions`` in shared memory."""

    def __init__(self, namespace: str):
        self.service_name = f"cogtraj/{namespace}/predictions"
        self._node = _node("cogtraj-planner-py")
        service = _join(
            lambda: self._node.service_builder(iox2.ServiceName.new(self.service_name))
            .publish_subscribe(iox2.Slice[TargetPrediction])
            .user_header(PredictionHeader),
            lambda b: b.enable_safe_overflow(True)
            .subscriber_max_buffer_size(PLANNER_BUFFER)
            .history_size(0)
            .max_publishers(1)
            .max_subscribers(SUBSCRIBERS)
            .max_nodes(MAX_NODES),
        )
        self._subscriber = service.subscriber_builder().create()
        self._listener = _event(self._node, self.service_name).listener_builder().create()

    def receive(self, timeout: float = 1.0):
        """The next set as ``(PredictionSet, sample)``, or ``None`` after ``timeout`` seconds.

        The arrays are views of the shared memory itself: they stay valid while ``sample`` is
        alive, and are returned to the server when it is deleted."""
        deadline = time.monotonic() + timeout
        while True:
            sample = self._subscriber.receive()
            if sample is not None:
                header_bytes = (ctypes.c_uint8 * PREDICTION_HEADER.itemsize).from_address(sample.user_header_ptr)
                header = np.frombuffer(header_bytes, dtype=PREDICTION_HEADER)[0]
                payload = sample.payload()
                # The header's count, checked against the slice: the 0.10 bindings report the
                # length of a slice of a service created elsewhere in bytes, not in elements.
                count = int(header["target_count"])
                if payload.len() not in (count, count * TARGET_PREDICTION.itemsize) or count > AGENT_CAPACITY:
                    raise ValueError(f"a set header says {count} targets, the sample holds {payload.len()} units")
                body = (ctypes.c_uint8 * (TARGET_PREDICTION.itemsize * count)).from_address(payload.as_ptr())
                targets = np.frombuffer(body, dtype=TARGET_PREDICTION, count=count)
                return PredictionSet(header=header, targets=targets), sample
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._listener.timed_wait(iox2.Duration.from_secs_f64(min(left, 0.05)))
