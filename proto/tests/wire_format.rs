//! `docs/wire-format.md` against the code: every shared-memory table's size, alignment, type
//! name and field offsets against the Rust types, and the zenoh prediction-set table against
//! bytes the Rust encoder writes. A change of either without the other fails here.

use std::collections::HashMap;
use std::mem::{align_of, offset_of, size_of};

use cogtraj_proto::codec::{self, ENVELOPE_BYTES, SCHEMA_VERSION};
use cogtraj_proto::{
    AgentFrame, AgentState, BehaviourScores, GaussianStep, ModelId, PredictionHeader, PredictionSet, SafetyScores,
    StageTimings, TargetPrediction,
};
use iceoryx2::prelude::ZeroCopySend;

/// One `### ...` section of the document: its heading and the rows of its table.
struct Section {
    heading: String,
    rows: Vec<Vec<String>>,
}

fn document() -> Vec<Section> {
    let path = cogtraj_proto::package_dir!().join("../docs/wire-format.md");
    let text = std::fs::read_to_string(path).expect("docs/wire-format.md is in the repository");
    let mut sections: Vec<Section> = Vec::new();
    for line in text.lines() {
        if let Some(heading) = line.strip_prefix("### ") {
            sections.push(Section { heading: heading.to_owned(), rows: Vec::new() });
        } else if let (Some(section), true) = (sections.last_mut(), line.starts_with("| ")) {
            let cells: Vec<String> = line.trim_matches('|').split('|').map(|c| c.trim().to_owned()).collect();
            // Skip the header and the separator row.
            if cells[0] != "offset" && !cells[0].starts_with("---") {
                section.rows.push(cells);
            }
        }
    }
    sections
}

/// The section of iceoryx2 type `name`, with its documented size and alignment.
fn type_section<'a>(sections: &'a [Section], name: &str) -> (&'a Section, usize, usize) {
    let s = sections
        .iter()
        .find(|s| s.heading.starts_with(&format!("`{name}`")))
        .unwrap_or_else(|| panic!("docs/wire-format.md has no section for {name}"));
    // "`name` (N bytes, alignment A)"
    let numbers: Vec<usize> = s
        .heading
        .split(|c: char| !c.is_ascii_digit())
        .filter(|t| !t.is_empty())
        .filter_map(|t| t.parse().ok())
        .collect();
    let (size, align) = (numbers[numbers.len() - 2], numbers[numbers.len() - 1]);
    (s, size, align)
}

/// Checks one type: its iceoryx2 type name, size and alignment, and each field's documented
/// offset and size against `fields` (name, offset, size) taken from the type itself.
fn check<T: ZeroCopySend>(sections: &[Section], fields: &[(&str, usize, usize)]) {
    // SAFETY: type_name only returns the name the derive attribute gave.
    let name = unsafe { <T as ZeroCopySend>::type_name() };
    let (section, size, align) = type_section(sections, name);
    assert_eq!(size, size_of::<T>(), "{name}: documented size");
    assert_eq!(align, align_of::<T>(), "{name}: documented alignment");
    let documented: Vec<(String, usize, usize)> =
        section.rows.iter().map(|r| (r[2].clone(), r[0].parse().unwrap(), r[1].parse().unwrap())).collect();
    let actual: Vec<(String, usize, usize)> = fields.iter().map(|&(f, o, s)| (f.to_owned(), o, s)).collect();
    assert_eq!(documented, actual, "{name}: fields, offsets and sizes");
    let covered: usize = fields.iter().map(|f| f.2).sum();
    assert_eq!(covered, size_of::<T>(), "{name}: no implicit padding");
}

macro_rules! fields {
    ($t:ty, $value:expr, [$($f:ident),* $(,)?]) => {{
        let v: $t = $value;
        vec![$((stringify!($f), offset_of!($t, $f), std::mem::size_of_val(&v.$f))),*]
    }};
}

#[test]
fn shared_memory_layouts_match_the_document() {
    let doc = document();
    check::<AgentState>(
        &doc,
        &fields!(
            AgentState,
            AgentState::default(),
            [id, lane, s, d, v_s, v_d, a_s, a_d, length, width, kind, reserved]
        ),
    );
    check::<AgentFrame>(
        &doc,
        &fields!(
            AgentFrame,
            AgentFrame::default(),
            [stream_id, agent_count, sequence, timestamp_ns, target_mode, target_count, targets, agents]
        ),
    );
    check::<StageTimings>(
        &doc,
        &fields!(StageTimings, StageTimings::default(), [receive_ns, features_ns, inference_ns]),
    );
    check::<PredictionHeader>(
        &doc,
        &fields!(
            PredictionHeader,
            PredictionHeader::default(),
            [stream_id, target_count, sequence, frame_timestamp_ns, published_at_ns, model, timings]
        ),
    );
    check::<GaussianStep>(&doc, &fields!(GaussianStep, GaussianStep::default(), [mu_s, mu_d, sigma_s, sigma_d, rho]));
    check::<SafetyScores>(&doc, &fields!(SafetyScores, SafetyScores::default(), [inverse_ttc, tet_s, tit_s2, rti]));
    check::<BehaviourScores>(&doc, &fields!(BehaviourScores, BehaviourScores::default(), [bmi, bti, bci]));
    check::<TargetPrediction>(
        &doc,
        &fields!(
            TargetPrediction,
            TargetPrediction::default(),
            [agent_id, mode_count, probabilities, modes, safety, behaviour]
        ),
    );
}

/// The documented offsets of the zenoh prediction set, read back from an encoded set: the
/// envelope, the header fields at the shared-memory offsets shifted by the envelope, the count,
/// and each target as its shared-memory bytes.
#[test]
fn the_zenoh_prediction_set_is_laid_out_as_documented() {
    let doc = document();
    let rows: HashMap<String, (usize, String)> = doc
        .iter()
        .find(|s| s.heading.starts_with("Prediction set (kind 1)"))
        .expect("a section for the zenoh prediction set")
        .rows
        .iter()
        .map(|r| (r[2].clone(), (r[0].parse().unwrap(), r[1].clone())))
        .collect();
    let envelope: HashMap<String, usize> = doc
        .iter()
        .find(|s| s.heading == "Envelope")
        .expect("an envelope section")
        .rows
        .iter()
        .map(|r| (r[2].clone(), r[0].parse().unwrap()))
        .collect();

    let header = PredictionHeader {
        stream_id: 7,
        target_count: 2,
        sequence: 0x0102_0304_0506_0708,
        frame_timestamp_ns: 1_700_000_000_123_456_789,
        published_at_ns: 1_700_000_000_124_000_000,
        model: ModelId::new("cognitive/engine-int8"),
        timings: StageTimings { receive_ns: 11, features_ns: 22, inference_ns: 33 },
    };
    let mut set = PredictionSet { header, ..PredictionSet::default() };
    for id in [42u32, 43] {
        let mut t = TargetPrediction::default();
        t.reset(id, 9);
        t.probabilities[8] = 0.25;
        t.modes[8][24] = GaussianStep { mu_s: 1.5, mu_d: -2.5, sigma_s: 0.5, sigma_d: 0.25, rho: 0.125 };
        t.behaviour.bci = 3.0;
        set.targets.push(t);
    }
    let bytes = codec::encode_prediction_set(set.view());

    assert_eq!(&bytes[envelope["magic"]..envelope["magic"] + 4], b"CGTJ");
    assert_eq!(u16::from_le_bytes([bytes[envelope["version"]], bytes[envelope["version"] + 1]]), SCHEMA_VERSION);
    assert_eq!(bytes[envelope["kind"]], 1);
    assert_eq!(bytes[envelope["reserved"]], 0);

    let header_at = rows["header"].0;
    assert_eq!(header_at, ENVELOPE_BYTES);
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    let f32_at = |at: usize| f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    assert_eq!(u32_at(header_at + offset_of!(PredictionHeader, stream_id)), 7);
    assert_eq!(u64_at(header_at + offset_of!(PredictionHeader, sequence)), set.header.sequence);
    assert_eq!(u64_at(header_at + offset_of!(PredictionHeader, frame_timestamp_ns)), set.header.frame_timestamp_ns);
    let model_at = header_at + offset_of!(PredictionHeader, model);
    assert_eq!(&bytes[model_at..model_at + 21], b"cognitive/engine-int8");
    assert_eq!(u64_at(header_at + offset_of!(PredictionHeader, timings) + 16), 33);

    let count_at = rows["count"].0;
    assert_eq!(count_at, header_at + size_of::<PredictionHeader>());
    assert_eq!(u64_at(count_at), 2);
    let targets_at = rows["targets"].0;
    assert_eq!(targets_at, count_at + 8);
    assert_eq!(rows["targets"].1, format!("{} x count", size_of::<TargetPrediction>()));
    assert_eq!(bytes.len(), targets_at + 2 * size_of::<TargetPrediction>(), "exactly 104 + 4572 x count bytes");
    let second = targets_at + size_of::<TargetPrediction>();
    assert_eq!(u32_at(second + offset_of!(TargetPrediction, agent_id)), 43);
    assert_eq!(u32_at(second + offset_of!(TargetPrediction, mode_count)), 9);
    assert_eq!(f32_at(second + offset_of!(TargetPrediction, probabilities) + 8 * 4), 0.25);
    let last_step = second + offset_of!(TargetPrediction, modes) + (8 * 25 + 24) * size_of::<GaussianStep>();
    assert_eq!(f32_at(last_step + offset_of!(GaussianStep, mu_d)), -2.5);
    assert_eq!(f32_at(last_step + offset_of!(GaussianStep, rho)), 0.125);
    assert_eq!(f32_at(second + offset_of!(TargetPrediction, behaviour) + 8), 3.0);
}
