//! [`ZenohEndpoints`]: where a zenoh session listens and connects, who may talk to it, and the
//! operator's zenoh config file for the rest.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::ClientError;
use crate::zenoh_security::{ZenohSecurity, json_list};

/// How a zenoh session takes part in the network (zenoh's own `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// Talks to the peers it connects to or that connect to it (gossip off): one host, or
    /// hosts that list each other.
    #[default]
    Peer,
    /// Talks only through the router it connects to: what each participant of a routed
    /// deployment uses (a router does not forward between peers that have gossip off).
    Client,
    /// Forwards between the clients and peers that connect to it: the router of a deployment
    /// (as `zenohd` does).
    Router,
}

impl ZenohMode {
    /// zenoh's name of the mode.
    pub fn name(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        }
    }
}

impl std::str::FromStr for ZenohMode {
    type Err = String;

    /// `peer`, `client` or `router`.
    fn from_str(s: &str) -> Result<Self, String> {
        [Self::Peer, Self::Client, Self::Router]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("zenoh mode {s:?} is not one of peer, client, router"))
    }
}

/// The network side of a zenoh session: a mode (peer unless said), explicit endpoints, no gossip,
/// and multicast scouting only when asked for. A router (`zenohd`, or a session in
/// [`ZenohMode::Router`]) or a remote host is reached by listing it in `connect`; behind a
/// router, every participant runs in [`ZenohMode::Client`].
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohEndpoints {
    /// Endpoints to listen on, for example `tcp/127.0.0.1:7447`. Empty: listen on none.
    pub listen: Vec<String>,
    /// Endpoints to connect to, for example `tcp/127.0.0.1:7447` or a router's address.
    pub connect: Vec<String>,
    /// Whether to discover peers by UDP multicast. By default, this is off.
    pub multicast_scouting: bool,
    /// Peer, client (behind a router) or router.
    pub mode: ZenohMode,
    /// A zenoh configuration file (zenoh's own JSON5 format) that the keys above and
    /// [`Self::security`] are written over: for everything cogtraj has no key of its own for
    /// (QoS, timeouts, transport options, interfaces). `None`: zenoh's defaults.
    pub config_file: Option<PathBuf>,
    /// Authentication and access control.
    pub security: ZenohSecurity,
}

impl ZenohEndpoints {
    /// Endpoints that connect to one address and listen on none: what a remote subscriber uses.
    pub fn connect_to(endpoint: impl Into<String>) -> Self {
        Self { connect: vec![endpoint.into()], ..Self::default() }
    }

    /// These endpoints in `mode`.
    pub fn in_mode(mut self, mode: ZenohMode) -> Self {
        self.mode = mode;
        self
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
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| ClientError::zenoh("read the config file", &path.display().to_string())(e))?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config.insert_json5(key, &value).map_err(ClientError::zenoh("configure", key))
        };
        set(&mut config, "mode", format!("\"{}\"", self.mode.name()))?;
        set(&mut config, "listen/endpoints", json_list(&self.listen))?;
        set(&mut config, "connect/endpoints", json_list(&self.connect))?;
        set(&mut config, "scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        set(&mut config, "scouting/gossip/enabled", "false".into())?;
        for (key, value) in self.security.config_entries()? {
            set(&mut config, key, value)?;
        }
        Ok(config)
    }

    /// The listen endpoints other hosts can reach: any whose address is not loopback
    /// (`127.0.0.0/8`, `::1`, `localhost`), `0.0.0.0` and `[::]` included.
    pub fn beyond_loopback(&self) -> Vec<&str> {
        self.listen
            .iter()
            .filter(|endpoint| {
                let address = endpoint.split_once('/').map_or(endpoint.as_str(), |(_, a)| a);
                let host = address.rsplit_once(':').map_or(address, |(h, _)| h).trim_matches(['[', ']']);
                !(host == "localhost" || host == "::1" || host.starts_with("127."))
            })
            .map(String::as_str)
            .collect()
    }

    /// These endpoints, authenticating as `user` with `password` when they connect.
    pub fn with_credentials(mut self, user: impl Into<String>, password: impl Into<String>) -> Self {
        self.security.user = Some(user.into());
        self.security.password = Some(password.into());
        self
    }

    /// Opens a zenoh session with these endpoints.
    ///
    /// # Errors
    /// [`ClientError::Zenoh`] when the configuration is invalid or a listen endpoint is taken.
    pub fn open(&self) -> Result<zenoh::Session, ClientError> {
        // Access control names who may talk; without it, say who could.
        let unguarded = if self.security.access.is_some() { Vec::new() } else { self.beyond_loopback() };
        for endpoint in unguarded {
            tracing::warn!(
                endpoint,
                "zenoh listens beyond loopback without access control: any host that reaches it can subscribe \
                 to and publish on this deployment's keys"
            );
        }
        use zenoh::Wait;
        let config = self.to_config()?;
        zenoh::open(config).wait().map_err(ClientError::zenoh("open a session", &self.describe()))
    }

    fn describe(&self) -> String {
        format!("listen {:?}, connect {:?}", self.listen, self.connect)
    }
}

#[cfg(test)]
mod loopback_tests {
    use super::*;

    /// Loopback listeners stay quiet; every address another host can reach is named.
    #[test]
    fn endpoints_beyond_loopback_are_found() {
        let endpoints = ZenohEndpoints {
            listen: [
                "tcp/127.0.0.1:7447",
                "tcp/localhost:1",
                "tcp/[::1]:2",
                "tcp/0.0.0.0:7447",
                "tcp/[::]:3",
                "tcp/10.0.0.5:4",
            ]
            .map(String::from)
            .to_vec(),
            ..ZenohEndpoints::default()
        };
        assert_eq!(endpoints.beyond_loopback(), ["tcp/0.0.0.0:7447", "tcp/[::]:3", "tcp/10.0.0.5:4"]);
    }
}
