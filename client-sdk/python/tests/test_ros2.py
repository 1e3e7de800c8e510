"""The server's ROS 2 output checked with an independent CDR implementation (rosbags), in one
process run by tests/tests/ros2.rs.

Subscribes to the server's cogtraj key and to the ROS 2 key, prints ``ready``, then takes the
sets both carry for the same frames: the CDR payload, deserialised by rosbags from the shipped
message definition, must equal the cogtraj set field by field; the type hash in the key and in
the publisher's liveliness token must be rosbags' RIHS01 of that definition; the attachment must
carry the set's sequence and time. Exits non-zero on the first failed check.
"""

import os
import queue
import sys
from pathlib import Path

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cogtraj_client import decode_prediction_set
from cogtraj_client.remote import _config

ROOT = Path(__file__).resolve().parents[3]
TYPE = "cogtraj_msgs/msg/PredictionSet"
FRAMES = int(os.environ.get("COGTRAJ_FRAMES", "10"))


def check(condition: bool, what: str) -> None:
    if not condition:
        print(f"FAILED: {what}", flush=True)
        sys.exit(1)


def main() -> None:
    namespace, endpoint = os.environ["COGTRAJ_NAMESPACE"], os.environ["COGTRAJ_ENDPOINT"]
    store = get_typestore(Stores.ROS2_JAZZY)
    definition = (ROOT / "proto/ros2/cogtraj_msgs/msg/PredictionSet.msg").read_text()
    store.register(get_types_from_msg(definition, TYPE))
    type_hash = store.hash_rihs01(TYPE)

    session = zenoh.open(_config([endpoint], [], "peer"))
    cogtraj_sets: "queue.Queue" = queue.Queue()
    ros_samples: "queue.Queue" = queue.Queue()
    topic = f"cogtraj/{namespace}/predictions"
    _a = session.declare_subscriber(topic, lambda s: cogtraj_sets.put(s.payload.to_bytes()))
    _b = session.declare_subscriber(f"0/{topic}/**", lambda s: ros_samples.put(s))
    # The server's liveliness tokens: the node and its publisher.
    tokens = []
    for _ in range(100):
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=1.0) if r.ok]
        if len(tokens) >= 2:
            break
    node = [t for t in tokens if "/NN/" in t]
    publisher = [t.split("/") for t in tokens if "/MP/" in t]
    check(len(node) == 1 and node[0].endswith("/NN/%/%/cogtraj_server"), f"one node token: {tokens}")
    check(len(publisher) == 1, f"one publisher token: {tokens}")
    p = publisher[0]
    check(p[0] == "@ros2_lv" and p[1] == "0" and p[5] == "MP" and p[6:9] == ["%", "%", "cogtraj_server"], f"{p}")
    check(p[9] == f"%cogtraj%{namespace}%predictions", f"mangled topic: {p[9]}")
    check(p[10] == "cogtraj_msgs::msg::dds_::PredictionSet_", f"dds type: {p[10]}")
    check(p[11] == type_hash, f"token hash {p[11]} is rosbags' {type_hash}")
    print("ready", flush=True)

    sets = {}
    for _ in range(FRAMES):
        s = decode_prediction_set(cogtraj_sets.get(timeout=20))
        sets[int(s.header["sequence"])] = s
    compared = 0
    for _ in range(FRAMES):
        sample = ros_samples.get(timeout=20)
        key = str(sample.key_expr)
        check(key == f"0/{topic}/cogtraj_msgs::msg::dds_::PredictionSet_/{type_hash}", f"data key {key}")
        msg = store.deserialize_cdr(sample.payload.to_bytes(), TYPE)
        s = sets[msg.sequence]
        n = len(s.targets)
        h = s.header
        check((msg.stream_id, msg.frame_timestamp_ns, msg.published_at_ns) ==
              (int(h["stream_id"]), int(h["frame_timestamp_ns"]), int(h["published_at_ns"])), "header fields")
        check(msg.model == s.model and msg.steps == 25 and msg.max_modes == 9, f"model {msg.model}")
        check(np.array_equal(msg.agent_id, s.targets["agent_id"]), "agent ids")
        check(np.array_equal(msg.mode_count, s.targets["mode_count"].astype(np.uint8)), "mode counts")
        check(np.array_equal(msg.mode_probability, s.targets["probabilities"].reshape(-1)), "probabilities")
        for field in ("mu_s", "mu_d", "sigma_s", "sigma_d", "rho"):
            check(np.array_equal(getattr(msg, field), s.targets["modes"][field].reshape(-1)), field)
        check(len(msg.mu_s) == n * 9 * 25, "flat step arrays")
        check(np.array_equal(msg.inverse_ttc, s.targets["safety"]["inverse_ttc"]), "inverse ttc")
        check(np.array_equal(msg.bmi, s.targets["behaviour"]["bmi"]), "bmi")
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else b""
        check(len(attachment) == 32, f"a 32-byte attachment, got {len(attachment)}")
        check(int.from_bytes(attachment[:8], "little", signed=True) == msg.sequence, "attachment sequence")
        check(int.from_bytes(attachment[8:16], "little", signed=True) == msg.published_at_ns, "attachment time")
        compared += 1
    print(f"ok: {compared} sets equal in CDR (rosbags) and cogtraj; type hash {type_hash}", flush=True)
    session.close()


if __name__ == "__main__":
    main()
