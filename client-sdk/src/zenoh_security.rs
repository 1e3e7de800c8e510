//! [`ZenohSecurity`]: who may talk to a zenoh session, and as whom it talks.
//!
//! zenoh's own mechanisms, configured for cogtraj's keys: user/password authentication of every
//! connection (a `user:password` dictionary on the listening side, credentials on the connecting
//! side) and access control on `cogtraj/<namespace>/**` (readers may subscribe and query;
//! publishers may also put and answer queries; everyone else is refused everything). Mutual TLS
//! needs zenoh's `transport_tls`, which this build does not compile in; a zenoh config file
//! ([`crate::ZenohEndpoints::config_file`]) sets everything else.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Authentication and access control of one zenoh session.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSecurity {
    /// A file of `user:password` lines: the users that may connect to this session. `None`:
    /// anyone who reaches a listen endpoint may connect.
    pub users_file: Option<PathBuf>,
    /// The user this session authenticates as when it connects to a session with a users file.
    pub user: Option<String>,
    /// That user's password.
    pub password: Option<String>,
    /// Access control on this session's connections; only with a users file (the users named here
    /// are the authenticated ones).
    pub access: Option<AccessControl>,
}

/// Access control of a session that serves one namespace: everything not allowed here is denied,
/// other key expressions included.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AccessControl {
    /// The namespace whose keys (`cogtraj/<namespace>/**`) the rules cover.
    pub namespace: String,
    /// Users that may subscribe to the predictions and query the metrics.
    pub readers: Vec<String>,
    /// Users that may also publish on the namespace and answer its queries (other servers behind
    /// a routing server, recorders replaying sets).
    pub publishers: Vec<String>,
}

/// Why a security setting cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SecurityError {
    /// A password without a user or a user without a password.
    #[error("zenoh credentials need both a user and a password")]
    HalfCredentials,
    /// Access control without a users file: the users it names could not be told apart.
    #[error("zenoh access control needs a users file (the users it names must authenticate)")]
    AccessWithoutUsers,
    /// A user name zenoh cannot carry.
    #[error("zenoh user {0:?} is empty or contains ':' or whitespace")]
    BadUser(String),
}

impl ZenohSecurity {
    /// The zenoh configuration keys and their JSON5 values that set this up.
    ///
    /// # Errors
    /// [`SecurityError`] for an inconsistent setting.
    pub fn config_entries(&self) -> Result<Vec<(&'static str, String)>, SecurityError> {
        let mut entries = Vec::new();
        match (&self.user, &self.password) {
            (Some(user), Some(password)) => {
                check_user(user)?;
                entries.push(("transport/auth/usrpwd/user", json_string(user)));
                entries.push(("transport/auth/usrpwd/password", json_string(password)));
            }
            (None, None) => {}
            _ => return Err(SecurityError::HalfCredentials),
        }
        if let Some(file) = &self.users_file {
            entries.push(("transport/auth/usrpwd/dictionary_file", json_string(&file.display().to_string())));
        }
        if let Some(access) = &self.access {
            if self.users_file.is_none() {
                return Err(SecurityError::AccessWithoutUsers);
            }
            entries.push(("access_control", access.to_json5()?));
        }
        Ok(entries)
    }
}

impl AccessControl {
    /// zenoh's `access_control` section for these rules.
    fn to_json5(&self) -> Result<String, SecurityError> {
        for user in self.readers.iter().chain(&self.publishers) {
            check_user(user)?;
        }
        let keys = json_list(&[format!("cogtraj/{}/**", self.namespace)]);
        // Subscribing and querying travel towards the server (ingress) and, through a routing
        // server, on to the publishers (egress); data and replies travel back.
        let read = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"];
        let deliver = ["put", "delete", "reply", "liveliness_token"];
        let publish = ["put", "delete", "reply", "declare_queryable", "liveliness_token"];
        let rule = |id: &str, messages: &[&str], flows: &[&str]| {
            format!(
                "{{id:{},messages:{},flows:{},permission:\"allow\",key_exprs:{keys}}}",
                json_string(id),
                json_list(messages),
                json_list(flows)
            )
        };
        let mut rules = vec![rule("read", &read, &["ingress", "egress"]), rule("deliver", &deliver, &["egress"])];
        let mut subjects = Vec::new();
        let mut policies = Vec::new();
        if !self.readers.is_empty() {
            subjects.push(format!("{{id:\"readers\",usernames:{}}}", json_list(&self.readers)));
            policies.push("{rules:[\"read\",\"deliver\"],subjects:[\"readers\"]}".to_owned());
        }
        if !self.publishers.is_empty() {
            rules.push(rule("publish", &publish, &["ingress"]));
            subjects.push(format!("{{id:\"publishers\",usernames:{}}}", json_list(&self.publishers)));
            policies.push("{rules:[\"read\",\"deliver\",\"publish\"],subjects:[\"publishers\"]}".to_owned());
        }
        Ok(format!(
            "{{enabled:true,default_permission:\"deny\",rules:[{}],subjects:[{}],policies:[{}]}}",
            rules.join(","),
            subjects.join(","),
            policies.join(",")
        ))
    }
}

fn check_user(user: &str) -> Result<(), SecurityError> {
    if user.is_empty() || user.contains(':') || user.chars().any(char::is_whitespace) {
        return Err(SecurityError::BadUser(user.to_owned()));
    }
    Ok(())
}

/// `s` as a JSON string literal.
pub(crate) fn json_string(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".to_owned())
}

/// `items` as a JSON list of strings.
pub(crate) fn json_list<S: AsRef<str>>(items: &[S]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| json_string(s.as_ref())).collect();
    format!("[{}]", quoted.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn access_control_is_a_section_zenoh_accepts() {
        let security = ZenohSecurity {
            users_file: Some("/etc/cogtraj/users".into()),
            user: None,
            password: None,
            access: Some(AccessControl {
                namespace: "car".into(),
                readers: vec!["planner".into()],
                publishers: vec!["server-b".into()],
            }),
        };
        let mut config = zenoh::Config::default();
        for (key, value) in security.config_entries().unwrap() {
            config.insert_json5(key, &value).unwrap_or_else(|e| panic!("{key} = {value}: {e}"));
        }
        let acl = config.get_json("access_control").unwrap();
        assert!(acl.contains("cogtraj/car/**") && acl.contains("planner") && acl.contains("\"deny\""), "{acl}");
    }

    #[test]
    fn inconsistent_settings_are_refused() {
        let half = ZenohSecurity { user: Some("a".into()), ..ZenohSecurity::default() };
        assert_eq!(half.config_entries(), Err(SecurityError::HalfCredentials));
        let access = ZenohSecurity { access: Some(AccessControl::default()), ..ZenohSecurity::default() };
        assert_eq!(access.config_entries(), Err(SecurityError::AccessWithoutUsers));
        let colon = ZenohSecurity { user: Some("a:b".into()), password: Some("p".into()), ..ZenohSecurity::default() };
        assert_eq!(colon.config_entries(), Err(SecurityError::BadUser("a:b".into())));
    }
}
