"""The Python clients against the real server, in one process run by tests/tests/python_clients.rs.

The clients open their iceoryx2 services before the server starts (who creates a service must
not matter), then the server is started from ``COGTRAJ_SERVER``; perception frames go in from
Python, sets come back to Python over shared memory and over zenoh. Exits non-zero on the first
failed check. Prints the numpy decoder's time per set.
"""

import ctypes
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cogtraj_client import (
    DecodeError,
    PerceptionPublisher,
    PlannerSubscriber,
    RemoteSubscriber,
    decode_prediction_set,
    wire,
)

ROOT = Path(__file__).resolve().parents[3]


def check_layouts_against_the_document() -> None:
    """Every documented size equals the numpy dtype's and the ctypes structure's."""
    doc = (ROOT / "docs" / "wire-format.md").read_text()
    sizes = {name: int(size) for name, size in re.findall(r"### `cogtraj::(\w+)/v1` \((\d+) bytes", doc)}
    pairs = {
        "AgentState": (wire.AGENT_STATE, wire.AgentState),
        "TargetPrediction": (wire.TARGET_PREDICTION, wire.TargetPrediction),
        "PredictionHeader": (wire.PREDICTION_HEADER, wire.PredictionHeader),
        "GaussianStep": (wire.GAUSSIAN_STEP, wire.GaussianStep),
        "StageTimings": (wire.STAGE_TIMINGS, wire.StageTimings),
    }
    for name, (dtype, struct) in pairs.items():
        assert dtype.itemsize == sizes[name] == ctypes.sizeof(struct), f"{name}: {dtype.itemsize} {sizes[name]}"
    assert ctypes.sizeof(wire.AgentFrame) == sizes["AgentFrame"]


def agents_at(t: float, n: int) -> np.ndarray:
    a = np.zeros(n, dtype=wire.AGENT_STATE)
    a["id"] = np.arange(1, n + 1)
    a["lane"] = np.arange(n) % 3
    a["s"] = 20.0 * t + 25.0 * (np.arange(n) // 3)
    a["d"] = 3.5 * (np.arange(n) % 3)
    a["v_s"] = 20.0
    a["length"], a["width"], a["kind"] = 4.5, 1.8, 1
    return a


def main() -> None:
    check_layouts_against_the_document()
    namespace, endpoint, server = os.environ["COGTRAJ_NAMESPACE"], os.environ["COGTRAJ_ENDPOINT"], os.environ["COGTRAJ_SERVER"]
    # The clients first: they create the services with the documented settings.
    perception = PerceptionPublisher(namespace, stream_id=3)
    planner = PlannerSubscriber(namespace)
    args = [server, "serve", "--namespace", namespace, "--zenoh-listen", endpoint, "--log-interval-s", "0"]
    args += ["--model", "constant-velocity", "--features"]
    # The server dies with this script (PR_SET_PDEATHSIG), so a crash here leaves nothing behind.
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    child = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, preexec_fn=lambda: libc.prctl(1, 15))
    closing = []
    try:
        line = child.stdout.readline()
        assert line.startswith("ready"), f"the server did not start after the Python clients: {line!r}"
        remote = RemoteSubscriber(namespace, [endpoint])
        closing.append(remote)
        deadline = time.monotonic() + 10
        while True:
            try:
                remote.metrics(timeout=1.0)
                break
            except TimeoutError:
                assert time.monotonic() < deadline, "the server's zenoh side did not answer"
        time.sleep(0.3)

        frames, n, targets = 30, 20, [2, 5, 7]
        local = []
        for k in range(frames):
            perception.send(agents_at(0.1 * k, n), targets=targets)
            # Read each set before the next frame: the planner's buffer holds 4 sets.
            got = planner.receive(timeout=2.0)
            assert got is not None, f"the planner got {len(local)} of {frames} sets"
            s, sample = got
            assert int(s.header["stream_id"]) == 3 and list(s.targets["agent_id"]) == targets, s.header
            local.append(int(s.header["sequence"]))
            mu = s.targets["modes"]["mu_s"][:, 0, 4]
            assert np.all(np.isfinite(mu)), mu
            del s, sample
            time.sleep(0.02)
        assert local == list(range(frames)), local

        remote_sets = []
        while len(remote_sets) < frames:
            s = remote.recv(timeout=2.0)
            assert s is not None, f"zenoh delivered {len(remote_sets)} of {frames} sets"
            remote_sets.append(s)
        last = remote_sets[-1]
        assert last.model.startswith("constant-velocity"), last.model
        # One second ahead (step 4) a car at 20 m/s is about 20 m further.
        ahead = last.most_likely()["mu_s"][:, 4] - agents_at(0.1 * (frames - 1), n)["s"][np.array(targets) - 1]
        assert np.all(np.abs(ahead - 20.0) < 1.0), ahead

        report = remote.metrics()
        assert report["counters"]["frames_received"] >= frames, report["counters"]
        assert any(s["stage"] == "end_to_end" for s in report["stages"])

        # Bad payloads: refused with a reason, never a crash.
        for bad in [b"", b"XXXX" + bytes(200), b"CGTJ" + bytes(4), b"CGTJ\x02\x00\x01\x00" + bytes(200)]:
            try:
                decode_prediction_set(bad)
                raise AssertionError(f"{bad[:8]!r} was accepted")
            except DecodeError:
                pass

        # The decoder's cost per set of 40 and 256 targets.
        for count in (40, 256):
            header = np.zeros(1, dtype=wire.PREDICTION_HEADER)
            header["target_count"] = count
            body = np.zeros(count, dtype=wire.TARGET_PREDICTION)
            payload = b"CGTJ" + (1).to_bytes(2, "little") + bytes([1, 0]) + header.tobytes() + count.to_bytes(8, "little") + body.tobytes()
            start, reps = time.perf_counter(), 2000
            for _ in range(reps):
                s = decode_prediction_set(payload)
                s.targets["modes"]["mu_s"]
            print(f"numpy decode of a {count}-target set: {(time.perf_counter() - start) / reps * 1e6:.1f} us")
        print(f"ok: {frames} frames from Python answered over shared memory and zenoh")
    finally:
        for c in closing:
            c.close()
        child.terminate()
        child.wait(timeout=10)


if __name__ == "__main__":
    try:
        main()
    except AssertionError as e:
        print(f"FAILED: {e}", file=sys.stderr)
        raise
