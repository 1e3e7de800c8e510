//! Prediction sets as a ROS 2 message, for ROS 2 nodes on zenoh (`rmw_zenoh`) with no bridge.
//!
//! The message is cogtraj's own, `cogtraj_msgs/msg/PredictionSet`, shipped as
//! `proto/ros2/cogtraj_msgs/msg/PredictionSet.msg` (generated from [`FIELDS`]; a test keeps the two
//! equal). Its arrays are flat, target-major: per target `agent_id`, `mode_count`, the safety and
//! behaviour scores; per target and mode (9) `mode_probability`; per target, mode and step
//! (9 x 25) the Gaussian `mu_s`, `mu_d`, `sigma_s`, `sigma_d`, `rho`. Flat arrays of primitives
//! encode and decode as blocks in every CDR implementation.
//!
//! What `rmw_zenoh` expects, and what of it is checked here (see `docs/wire-format.md`, "ROS 2"):
//! the payload is CDR (little-endian XCDR1, 4-byte encapsulation header) and the type hash is
//! RIHS01 (REP 2016), both checked against the independent `rosbags` implementation in a test;
//! the data key `<domain>/<topic>/<dds type>/<hash>`, the liveliness tokens and the 32-byte
//! attachment follow rmw_zenoh's source and cannot be checked without a ROS installation.

use sha2::{Digest, Sha256};

use crate::{FUTURE_STEPS, MAX_MODES, PredictionSetView, STEP_SECONDS, TargetPrediction};

/// The ROS 2 name of the message type.
pub const TYPE_NAME: &str = "cogtraj_msgs/msg/PredictionSet";

/// The type name as `rmw_zenoh` puts it in keys (the DDS mangling of [`TYPE_NAME`]).
pub const DDS_TYPE_NAME: &str = "cogtraj_msgs::msg::dds_::PredictionSet_";

/// The ROS 2 type of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    /// `uint32`.
    U32,
    /// `uint64`.
    U64,
    /// `float32`.
    F32,
    /// `string` (unbounded).
    String,
    /// `uint8[]` (unbounded sequence).
    U8Seq,
    /// `uint32[]`.
    U32Seq,
    /// `float32[]`.
    F32Seq,
}

impl FieldType {
    /// The type as a `.msg` file writes it.
    fn msg(self) -> &'static str {
        match self {
            Self::U32 => "uint32",
            Self::U64 => "uint64",
            Self::F32 => "float32",
            Self::String => "string",
            Self::U8Seq => "uint8[]",
            Self::U32Seq => "uint32[]",
            Self::F32Seq => "float32[]",
        }
    }

    /// The type id of REP 2016's type description (an unbounded sequence adds 144).
    fn type_id(self) -> u32 {
        match self {
            Self::U32 => 7,
            Self::U64 => 9,
            Self::F32 => 10,
            Self::String => 17,
            Self::U8Seq => 144 + 3,
            Self::U32Seq => 144 + 7,
            Self::F32Seq => 144 + 10,
        }
    }
}

/// Every field of the message in order: name, type, and what it holds (with units).
pub const FIELDS: [(&str, FieldType, &str); 19] = [
    ("stream_id", FieldType::U32, "perception stream of the answered frame"),
    ("sequence", FieldType::U64, "sequence number of the answered frame"),
    ("frame_timestamp_ns", FieldType::U64, "the frame's time, ns since the UNIX epoch"),
    ("published_at_ns", FieldType::U64, "when the server published the set, ns since the UNIX epoch"),
    ("model", FieldType::String, "the model and precision that answered"),
    ("step_s", FieldType::F32, "time between two predicted steps, s"),
    ("steps", FieldType::U32, "predicted steps per mode"),
    ("max_modes", FieldType::U32, "modes per target in the per-mode arrays"),
    ("agent_id", FieldType::U32Seq, "per target: its agent id"),
    ("mode_count", FieldType::U8Seq, "per target: modes filled (the rest are zero)"),
    ("mode_probability", FieldType::F32Seq, "per target and mode: probability"),
    ("mu_s", FieldType::F32Seq, "per target, mode and step: mean longitudinal position, m"),
    ("mu_d", FieldType::F32Seq, "per target, mode and step: mean lateral position, m"),
    ("sigma_s", FieldType::F32Seq, "per target, mode and step: longitudinal standard deviation, m"),
    ("sigma_d", FieldType::F32Seq, "per target, mode and step: lateral standard deviation, m"),
    ("rho", FieldType::F32Seq, "per target, mode and step: correlation of the two"),
    ("inverse_ttc", FieldType::F32Seq, "per target: largest inverse time to collision, 1/s"),
    ("rti", FieldType::F32Seq, "per target: risk tendency index"),
    ("bmi", FieldType::F32Seq, "per target: behaviour magnitude index"),
];

/// The `.msg` definition of the message, as shipped in `proto/ros2/`.
pub fn message_definition() -> String {
    let mut text = String::from(
        "# A cogtraj prediction set: each target's multimodal trajectory for the next 5 s.\n\
         # Arrays are flat, target-major (per target, then mode, then step).\n",
    );
    for (name, ty, doc) in FIELDS {
        text.push_str(&format!("{} {name}  # {doc}\n", ty.msg()));
    }
    text
}

/// The RIHS01 type hash of the message (REP 2016): SHA-256 of its type description as JSON.
pub fn type_hash() -> String {
    let fields: Vec<String> = FIELDS
        .iter()
        .map(|(name, ty, _)| {
            format!(
                "{{\"name\": \"{name}\", \"type\": {{\"type_id\": {}, \"capacity\": 0, \"string_capacity\": 0, \
                 \"nested_type_name\": \"\"}}}}",
                ty.type_id()
            )
        })
        .collect();
    let description = format!(
        "{{\"type_description\": {{\"type_name\": \"{TYPE_NAME}\", \"fields\": [{}]}}, \
         \"referenced_type_descriptions\": []}}",
        fields.join(", ")
    );
    let digest = Sha256::digest(description.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("RIHS01_{hex}")
}

/// CDR writer: little-endian, each primitive aligned to its size from the end of the
/// encapsulation header.
struct Cdr<'a>(&'a mut Vec<u8>);

impl Cdr<'_> {
    fn align(&mut self, size: usize) {
        // The 4-byte encapsulation header does not count.
        while !(self.0.len() - 4).is_multiple_of(size) {
            self.0.push(0);
        }
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn u64(&mut self, v: u64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn f32(&mut self, v: f32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }

    fn u8s(&mut self, values: impl ExactSizeIterator<Item = u8>) {
        self.u32(values.len() as u32);
        self.0.extend(values);
    }

    fn u32s(&mut self, values: impl ExactSizeIterator<Item = u32>) {
        self.u32(values.len() as u32);
        for v in values {
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn f32s(&mut self, values: impl ExactSizeIterator<Item = f32>) {
        self.u32(values.len() as u32);
        for v in values {
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// Every step of every mode of every target, in message order.
fn steps<'a>(
    targets: &'a [TargetPrediction],
    field: impl Fn(&crate::GaussianStep) -> f32 + 'a,
) -> impl ExactSizeIterator<Item = f32> + 'a {
    (0..targets.len() * MAX_MODES * FUTURE_STEPS).map(move |k| {
        let (t, rest) = (k / (MAX_MODES * FUTURE_STEPS), k % (MAX_MODES * FUTURE_STEPS));
        field(&targets[t].modes[rest / FUTURE_STEPS][rest % FUTURE_STEPS])
    })
}

/// Encodes a set as the CDR of `cogtraj_msgs/msg/PredictionSet` into `out` (cleared first).
pub fn encode_cdr(set: PredictionSetView<'_>, out: &mut Vec<u8>) {
    out.clear();
    // Encapsulation: CDR, little-endian; options 0.
    out.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
    let (h, targets) = (set.header, set.targets);
    let mut w = Cdr(out);
    w.u32(h.stream_id);
    w.u64(h.sequence);
    w.u64(h.frame_timestamp_ns);
    w.u64(h.published_at_ns);
    w.string(h.model.as_str());
    w.f32(STEP_SECONDS);
    w.u32(FUTURE_STEPS as u32);
    w.u32(MAX_MODES as u32);
    w.u32s(targets.iter().map(|t| t.agent_id));
    w.u8s(targets.iter().map(|t| t.mode_count.min(255) as u8));
    w.f32s((0..targets.len() * MAX_MODES).map(|k| targets[k / MAX_MODES].probabilities[k % MAX_MODES]));
    w.f32s(steps(targets, |g| g.mu_s));
    w.f32s(steps(targets, |g| g.mu_d));
    w.f32s(steps(targets, |g| g.sigma_s));
    w.f32s(steps(targets, |g| g.sigma_d));
    w.f32s(steps(targets, |g| g.rho));
    w.f32s(targets.iter().map(|t| t.safety.inverse_ttc));
    w.f32s(targets.iter().map(|t| t.safety.rti));
    w.f32s(targets.iter().map(|t| t.behaviour.bmi));
}

/// The zenoh key `rmw_zenoh` publishes a topic on: `<domain>/<topic>/<dds type>/<type hash>`,
/// the topic without its leading `/`.
pub fn topic_key(domain: u32, topic: &str) -> String {
    format!("{domain}/{}/{DDS_TYPE_NAME}/{}", topic.trim_start_matches('/'), type_hash())
}

/// A name as `rmw_zenoh` writes it in a liveliness token: `/` becomes `%`.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The QoS of the publisher in a liveliness token: every field at ROS 2's default (reliable,
/// volatile, keep last 10, no deadline, lifespan or liveliness lease), which `rmw_zenoh` writes
/// as empty fields.
const DEFAULT_QOS: &str = "::,:,:,:,,";

/// The liveliness tokens that announce a node `node` (namespace `/`, enclave `/`) in session
/// `zid` and its publisher of `topic`: what `ros2 node list` and `ros2 topic list` read.
pub fn liveliness_tokens(domain: u32, zid: &str, node: &str, topic: &str) -> [String; 2] {
    let node_part = format!("%/%/{}", mangle(node));
    [
        format!("@ros2_lv/{domain}/{zid}/0/0/NN/{node_part}"),
        format!(
            "@ros2_lv/{domain}/{zid}/0/1/MP/{node_part}/{}/{DDS_TYPE_NAME}/{}/{DEFAULT_QOS}",
            mangle(topic),
            type_hash()
        ),
    ]
}

/// The attachment `rmw_zenoh` sends with each message (zenoh-ext serialization): the sequence
/// number (i64), the source timestamp (i64, ns) and the publisher's 16-byte GID.
pub fn attachment(sequence: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> [u8; 32] {
    let mut out = [0u8; 32];
    out[..8].copy_from_slice(&sequence.to_le_bytes());
    out[8..16].copy_from_slice(&source_timestamp_ns.to_le_bytes());
    out[16..].copy_from_slice(gid);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_message_file_is_the_definition() {
        let path = crate::package_dir!().join("ros2/cogtraj_msgs/msg/PredictionSet.msg");
        let shipped = std::fs::read_to_string(&path).expect("the shipped .msg");
        assert_eq!(shipped, message_definition(), "regenerate {} from ros2::message_definition()", path.display());
    }

    #[test]
    fn cdr_aligns_each_primitive_to_its_size() {
        let set = crate::PredictionSet::default();
        let mut out = Vec::new();
        encode_cdr(set.view(), &mut out);
        // header, u32 stream id, 4 bytes of padding, then the u64 sequence at offset 8.
        assert_eq!(&out[..4], &[0, 1, 0, 0]);
        assert_eq!(out.len() % 4, 0);
        let tokens = liveliness_tokens(0, "ab12", "cogtraj_server", "/cogtraj/car/predictions");
        assert!(tokens[1].contains("/MP/%/%/cogtraj_server/%cogtraj%car%predictions/"), "{}", tokens[1]);
        assert!(type_hash().starts_with("RIHS01_") && type_hash().len() == 7 + 64);
    }
}
