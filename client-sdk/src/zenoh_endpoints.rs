//! [`ZenohEndpoints`]: where a zenoh session listens and connects, and nothing else.

use serde::{Deserialize, Serialize};

use crate::ClientError;

/// The network side of a zenoh session: peer mode, explicit endpoints, no gossip, and multicast
/// scouting only when asked for. A router (`zenohd`) or a remote host is reached by listing it in
/// `connect`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohEndpoints {
    /// Endpoints to listen on, for example `tcp/127.0.0.1:7447`. Empty: listen on none.
    pub listen: Vec<String>,
    /// Endpoints to connect to, for example `tcp/127.0.0.1:7447` or a router's address.
    pub connect: Vec<String>,
    /// Whether to discover peers by UDP multicast. By default, this is off.
    pub multicast_scouting: bool,
}

impl ZenohEndpoints {
    /// Endpoints that connect to one address and listen on none: what a remote subscriber uses.
    pub fn connect_to(endpoint: impl Into<String>) -> Self {
        Self { connect: vec![endpoint.into()], ..Self::default() }
    }

    /// Endpoints that listen on one address and connect to none: what the server uses.
    pub fn listen_on(endpoint: impl Into<String>) -> Self {
        Self { listen: vec![endpoint.into()], ..Self::default() }
    }

    /// The zenoh configuration for these endpoints.
    ///
    /// # Errors
    /// [`ClientError::Zenoh`] when an endpoint is not a valid zenoh locator.
    pub fn to_config(&self) -> Result<zenoh::Config, ClientError> {
        let mut config = zenoh::Config::default();
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config.insert_json5(key, &value).map_err(ClientError::zenoh("configure", key))
        };
        set(&mut config, "mode", "\"peer\"".into())?;
        set(&mut config, "listen/endpoints", json_list(&self.listen))?;
        set(&mut config, "connect/endpoints", json_list(&self.connect))?;
        set(&mut config, "scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        set(&mut config, "scouting/gossip/enabled", "false".into())?;
        Ok(config)
    }

    /// Opens a zenoh session with these endpoints.
    ///
    /// # Errors
    /// [`ClientError::Zenoh`] when the configuration is invalid or a listen endpoint is taken.
    pub fn open(&self) -> Result<zenoh::Session, ClientError> {
        use zenoh::Wait;
        let config = self.to_config()?;
        zenoh::open(config).wait().map_err(ClientError::zenoh("open a session", &self.describe()))
    }

    fn describe(&self) -> String {
        format!("listen {:?}, connect {:?}", self.listen, self.connect)
    }
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}
