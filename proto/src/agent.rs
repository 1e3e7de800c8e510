//! One perceived agent: [`AgentState`].

use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};
use serde::{Deserialize, Serialize};

/// Who drives an agent. Stored on the wire as one byte ([`AgentState::kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum AgentKind {
    /// Perception could not tell.
    Unknown = 0,
    /// A human-driven vehicle.
    Human = 1,
    /// An automated vehicle (ACC, CACC or fully automated).
    Automated = 2,
}

/// A kind byte that names no [`AgentKind`]: the writer speaks another version of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown agent kind code {0} (expected 0 unknown, 1 human, 2 automated)")]
pub struct UnknownAgentKind(pub u8);

impl TryFrom<u8> for AgentKind {
    type Error = UnknownAgentKind;

    fn try_from(code: u8) -> Result<Self, Self::Error> {
        match code {
            0 => Ok(Self::Unknown),
            1 => Ok(Self::Human),
            2 => Ok(Self::Automated),
            other => Err(UnknownAgentKind(other)),
        }
    }
}

/// The state of one agent at one instant, in road-aligned coordinates.
///
/// 44 bytes, `#[repr(C)]`, plain old data so that it can live in shared memory. Every field is
/// public so perception can write it in place; the server validates it
/// ([`AgentState::first_non_finite`], [`AgentState::agent_kind`]) before use.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[type_name("cogtraj::AgentState/v1")]
#[repr(C)]
pub struct AgentState {
    /// Track id, unique within a frame and stable over time.
    pub id: u32,
    /// Lane id the agent's reference point is in (perception's numbering; lanes to the left have
    /// larger `d`).
    pub lane: i32,
    /// Longitudinal position along the road, metres.
    pub s: f32,
    /// Lateral position across the road, metres, positive to the left.
    pub d: f32,
    /// Longitudinal velocity, m/s.
    pub v_s: f32,
    /// Lateral velocity, m/s.
    pub v_d: f32,
    /// Longitudinal acceleration, m/s^2.
    pub a_s: f32,
    /// Lateral acceleration, m/s^2.
    pub a_d: f32,
    /// Vehicle length along the road, metres.
    pub length: f32,
    /// Vehicle width across the road, metres.
    pub width: f32,
    /// [`AgentKind`] as a byte; read it with [`AgentState::agent_kind`].
    pub kind: u8,
    /// Explicit padding so the layout has no uninitialised bytes; always zero.
    pub reserved: [u8; 3],
}

impl AgentState {
    /// An agent at the origin, at rest, with a typical passenger-car size (4.5 m x 1.8 m).
    pub fn new(id: u32, kind: AgentKind) -> Self {
        Self { id, kind: kind as u8, length: 4.5, width: 1.8, ..Self::default() }
    }

    /// Sets the road-aligned position (`s`, `d`), metres.
    pub fn with_position(mut self, s: f32, d: f32) -> Self {
        (self.s, self.d) = (s, d);
        self
    }

    /// Sets the velocity (`v_s`, `v_d`), m/s.
    pub fn with_velocity(mut self, v_s: f32, v_d: f32) -> Self {
        (self.v_s, self.v_d) = (v_s, v_d);
        self
    }

    /// Sets the acceleration (`a_s`, `a_d`), m/s^2.
    pub fn with_acceleration(mut self, a_s: f32, a_d: f32) -> Self {
        (self.a_s, self.a_d) = (a_s, a_d);
        self
    }

    /// Sets the lane id.
    pub fn with_lane(mut self, lane: i32) -> Self {
        self.lane = lane;
        self
    }

    /// The agent's kind.
    ///
    /// # Errors
    /// [`UnknownAgentKind`] when the kind byte names no kind.
    pub fn agent_kind(&self) -> Result<AgentKind, UnknownAgentKind> {
        AgentKind::try_from(self.kind)
    }

    /// The name of the first field that is NaN or infinite, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        let fields = [
            ("s", self.s),
            ("d", self.d),
            ("v_s", self.v_s),
            ("v_d", self.v_d),
            ("a_s", self.a_s),
            ("a_d", self.a_d),
            ("length", self.length),
            ("width", self.width),
        ];
        fields.into_iter().find(|(_, v)| !v.is_finite()).map(|(name, _)| name)
    }
}
