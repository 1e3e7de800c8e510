"""The wire format of docs/wire-format.md: numpy dtypes for decoding in bulk, ctypes structures
with the iceoryx2 type names for shared memory, and the zenoh prediction-set decoder.

The dtypes and structures are the same bytes as the Rust ``#[repr(C)]`` types; the test
``tests/test_clients.py`` checks their sizes against the document's tables.
"""

import ctypes
from dataclasses import dataclass

import numpy as np

SCHEMA_VERSION = 1
MAGIC = b"CGTJ"
KIND_PREDICTION_SET = 1
ENVELOPE_BYTES = 8
AGENT_CAPACITY = 256
FUTURE_STEPS = 25
MAX_MODES = 9

# --- numpy dtypes (little endian, no padding) ---------------------------------------------------

GAUSSIAN_STEP = np.dtype(
    [("mu_s", "<f4"), ("mu_d", "<f4"), ("sigma_s", "<f4"), ("sigma_d", "<f4"), ("rho", "<f4")]
)
SAFETY_SCORES = np.dtype([("inverse_ttc", "<f4"), ("tet_s", "<f4"), ("tit_s2", "<f4"), ("rti", "<f4")])
BEHAVIOUR_SCORES = np.dtype([("bmi", "<f4"), ("bti", "<f4"), ("bci", "<f4")])
TARGET_PREDICTION = np.dtype(
    [
        ("agent_id", "<u4"),
        ("mode_count", "<u4"),
        ("probabilities", "<f4", (MAX_MODES,)),
        ("modes", GAUSSIAN_STEP, (MAX_MODES, FUTURE_STEPS)),
        ("safety", SAFETY_SCORES),
        ("behaviour", BEHAVIOUR_SCORES),
    ]
)
STAGE_TIMINGS = np.dtype([("receive_ns", "<u8"), ("features_ns", "<u8"), ("inference_ns", "<u8")])
PREDICTION_HEADER = np.dtype(
    [
        ("stream_id", "<u4"),
        ("target_count", "<u4"),
        ("sequence", "<u8"),
        ("frame_timestamp_ns", "<u8"),
        ("published_at_ns", "<u8"),
        ("model", "S32"),
        ("timings", STAGE_TIMINGS),
    ]
)
AGENT_STATE = np.dtype(
    [
        ("id", "<u4"),
        ("lane", "<i4"),
        ("s", "<f4"),
        ("d", "<f4"),
        ("v_s", "<f4"),
        ("v_d", "<f4"),
        ("a_s", "<f4"),
        ("a_d", "<f4"),
        ("length", "<f4"),
        ("width", "<f4"),
        ("kind", "u1"),
        ("reserved", "u1", (3,)),
    ]
)
HEADER_AT = ENVELOPE_BYTES
COUNT_AT = HEADER_AT + PREDICTION_HEADER.itemsize
TARGETS_AT = COUNT_AT + 8


class DecodeError(ValueError):
    """A payload that is not a cogtraj prediction set of this schema version."""


@dataclass
class PredictionSet:
    """One decoded set: ``header`` is a numpy record of ``PREDICTION_HEADER``; ``targets`` a
    structured array of ``TARGET_PREDICTION``, so ``targets["modes"]["mu_s"]`` is a
    ``(targets, 9, 25)`` array of metres and ``targets["probabilities"]`` ``(targets, 9)``."""

    header: np.void
    targets: np.ndarray

    @property
    def model(self) -> str:
        return bytes(self.header["model"]).rstrip(b"\0").decode("ascii", "replace")

    def most_likely(self) -> np.ndarray:
        """The most probable mode of each target: ``(targets, 25)`` of ``GAUSSIAN_STEP``."""
        probabilities = self.targets["probabilities"].copy()
        counts = self.targets["mode_count"]
        probabilities[np.arange(MAX_MODES)[None, :] >= counts[:, None]] = -1.0
        best = probabilities.argmax(axis=1)
        return self.targets["modes"][np.arange(len(self.targets)), best]


def decode_prediction_set(payload: bytes) -> PredictionSet:
    """Decodes a zenoh prediction set without a loop over fields: numpy views of the bytes.

    Raises ``DecodeError`` naming the problem for a foreign, truncated, oversized or
    other-version payload."""
    buf = memoryview(payload)
    if len(buf) < TARGETS_AT:
        raise DecodeError(f"{len(buf)} bytes is shorter than a prediction set's {TARGETS_AT}-byte header")
    if bytes(buf[0:4]) != MAGIC:
        raise DecodeError(f"magic {bytes(buf[0:4])!r} is not {MAGIC!r}: not a cogtraj message")
    version = int.from_bytes(buf[4:6], "little")
    if version != SCHEMA_VERSION:
        raise DecodeError(f"schema version {version}, this client reads version {SCHEMA_VERSION}")
    if buf[6] != KIND_PREDICTION_SET:
        raise DecodeError(f"message kind {buf[6]} is not a prediction set ({KIND_PREDICTION_SET})")
    count = int.from_bytes(buf[COUNT_AT:TARGETS_AT], "little")
    if count > AGENT_CAPACITY:
        raise DecodeError(f"{count} targets is more than the {AGENT_CAPACITY} a set can hold")
    expected = TARGETS_AT + count * TARGET_PREDICTION.itemsize
    if len(buf) != expected:
        raise DecodeError(f"{len(buf)} bytes, but {count} targets make {expected}")
    header = np.frombuffer(buf, dtype=PREDICTION_HEADER, count=1, offset=HEADER_AT)[0]
    if int(header["target_count"]) != count:
        raise DecodeError(f"header says {int(header['target_count'])} targets, the body holds {count}")
    targets = np.frombuffer(buf, dtype=TARGET_PREDICTION, count=count, offset=TARGETS_AT)
    return PredictionSet(header=header, targets=targets)


# --- ctypes structures for iceoryx2 (the same bytes, with the Rust type names) -------------------


class AgentState(ctypes.Structure):
    """``cogtraj::AgentState/v1``: 44 bytes."""

    _fields_ = [
        ("id", ctypes.c_uint32),
        ("lane", ctypes.c_int32),
        ("s", ctypes.c_float),
        ("d", ctypes.c_float),
        ("v_s", ctypes.c_float),
        ("v_d", ctypes.c_float),
        ("a_s", ctypes.c_float),
        ("a_d", ctypes.c_float),
        ("length", ctypes.c_float),
        ("width", ctypes.c_float),
        ("kind", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::AgentState/v1"


class AgentFrame(ctypes.Structure):
    """``cogtraj::AgentFrame/v1``: 12,320 bytes, alignment 8."""

    _fields_ = [
        ("stream_id", ctypes.c_uint32),
        ("agent_count", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("timestamp_ns", ctypes.c_uint64),
        ("target_mode", ctypes.c_uint32),
        ("target_count", ctypes.c_uint32),
        ("targets", ctypes.c_uint32 * AGENT_CAPACITY),
        ("agents", AgentState * AGENT_CAPACITY),
    ]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::AgentFrame/v1"


class GaussianStep(ctypes.Structure):
    """``cogtraj::GaussianStep/v1``: 20 bytes."""

    _fields_ = [(n, ctypes.c_float) for n in ("mu_s", "mu_d", "sigma_s", "sigma_d", "rho")]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::GaussianStep/v1"


class SafetyScores(ctypes.Structure):
    """``cogtraj::SafetyScores/v1``: 16 bytes."""

    _fields_ = [(n, ctypes.c_float) for n in ("inverse_ttc", "tet_s", "tit_s2", "rti")]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::SafetyScores/v1"


class BehaviourScores(ctypes.Structure):
    """``cogtraj::BehaviourScores/v1``: 12 bytes."""

    _fields_ = [(n, ctypes.c_float) for n in ("bmi", "bti", "bci")]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::BehaviourScores/v1"


class TargetPrediction(ctypes.Structure):
    """``cogtraj::TargetPrediction/v1``: 4,572 bytes."""

    _fields_ = [
        ("agent_id", ctypes.c_uint32),
        ("mode_count", ctypes.c_uint32),
        ("probabilities", ctypes.c_float * MAX_MODES),
        ("modes", (GaussianStep * FUTURE_STEPS) * MAX_MODES),
        ("safety", SafetyScores),
        ("behaviour", BehaviourScores),
    ]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::TargetPrediction/v1"


class StageTimings(ctypes.Structure):
    """``cogtraj::StageTimings/v1``: 24 bytes."""

    _fields_ = [(n, ctypes.c_uint64) for n in ("receive_ns", "features_ns", "inference_ns")]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::StageTimings/v1"


class PredictionHeader(ctypes.Structure):
    """``cogtraj::PredictionHeader/v1``: 88 bytes, alignment 8."""

    _fields_ = [
        ("stream_id", ctypes.c_uint32),
        ("target_count", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("frame_timestamp_ns", ctypes.c_uint64),
        ("published_at_ns", ctypes.c_uint64),
        ("model", ctypes.c_uint8 * 32),
        ("timings", StageTimings),
    ]

    @staticmethod
    def type_name() -> str:
        return "cogtraj::PredictionHeader/v1"
