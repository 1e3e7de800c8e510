//! [`ZenohSecurity`]: who may talk to a zenoh session, and as whom it talks.
//!
//! zenoh's own mechanisms, configured for cogtraj's keys: user/password authentication of every
//! connection (a `user:password` dictionary on the listening side, credentials on the connecting
//! side), TLS on `tls/...` endpoints (mutual when the listening side asks for client
//! certificates, which then name the peer by their common name), and access control on
//! `cogtraj/<namespace>/**` (readers may subscribe and query; publishers may also put and answer
//! queries; everyone else is refused everything). A zenoh config file
//! ([`crate::ZenohEndpoints::config_file`]) sets everything else.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Authentication and access control of one zenoh session. Its `Debug` leaves the password out.
#[derive(Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSecurity {
    /// A file of `user:password` lines: the users that may connect to this session. `None`:
    /// anyone who reaches a listen endpoint may connect.
    pub users_file: Option<PathBuf>,
    /// The user this session authenticates as when it connects to a session with a users file.
    pub user: Option<String>,
    /// That user's password.
    pub password: Option<String>,
    /// TLS for `tls/...` endpoints.
    pub tls: Option<TlsFiles>,
    /// Access control on this session's connections; only with a users file or mutual TLS (the
    /// names it lists are authenticated user names or certificate common names).
    pub access: Option<AccessControl>,
}

impl std::fmt::Debug for ZenohSecurity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohSecurity")
            .field("users_file", &self.users_file)
            .field("user", &self.user)
            .field("password", &self.password.as_ref().map(|_| "<hidden>"))
            .field("tls", &self.tls)
            .field("access", &self.access)
            .finish()
    }
}

/// The PEM files of a TLS session: the certificate authority that signs every participant's
/// certificate, and this participant's own certificate and key (used both to listen and to
/// connect).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TlsFiles {
    /// The CA certificate that peers' certificates must be signed by.
    pub ca_certificate: PathBuf,
    /// This participant's certificate (its common name is its name in access control).
    pub certificate: PathBuf,
    /// This participant's private key.
    pub private_key: PathBuf,
    /// Mutual TLS: present this certificate when connecting, and require one of every peer that
    /// connects. Off: only the listening side shows a certificate.
    pub mutual: bool,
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
    /// Access control without a users file or mutual TLS: the names it lists could not be told
    /// apart.
    #[error("zenoh access control needs a users file or mutual TLS (the peers it names must authenticate)")]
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
        let mutual = self.tls.as_ref().is_some_and(|t| t.mutual);
        if let Some(tls) = &self.tls {
            let path = |p: &PathBuf| json_string(&p.display().to_string());
            entries.push(("transport/link/tls/root_ca_certificate", path(&tls.ca_certificate)));
            entries.push(("transport/link/tls/listen_certificate", path(&tls.certificate)));
            entries.push(("transport/link/tls/listen_private_key", path(&tls.private_key)));
            entries.push(("transport/link/tls/connect_certificate", path(&tls.certificate)));
            entries.push(("transport/link/tls/connect_private_key", path(&tls.private_key)));
            entries.push(("transport/link/tls/enable_mtls", tls.mutual.to_string()));
        }
        if let Some(access) = &self.access {
            if self.users_file.is_none() && !mutual {
                return Err(SecurityError::AccessWithoutUsers);
            }
            entries.push(("access_control", access.to_json5(self.users_file.is_some(), mutual)?));
        }
        Ok(entries)
    }
}

impl AccessControl {
    /// zenoh's `access_control` section for these rules; the names match authenticated user names
    /// (`by_user`) and certificate common names (`by_certificate`).
    fn to_json5(&self, by_user: bool, by_certificate: bool) -> Result<String, SecurityError> {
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
        // One subject per kind of name: a subject's fields must all match at once.
        let mut grant = |id: &str, names: &[String], granted: &str| {
            let mut ids = Vec::new();
            for (field, on) in [("usernames", by_user), ("cert_common_names", by_certificate)] {
                if on && !names.is_empty() {
                    let subject = format!("{id}-{field}");
                    subjects.push(format!("{{id:{},{field}:{}}}", json_string(&subject), json_list(names)));
                    ids.push(subject);
                }
            }
            if !ids.is_empty() {
                policies.push(format!("{{rules:{granted},subjects:{}}}", json_list(&ids)));
            }
        };
        grant("readers", &self.readers, "[\"read\",\"deliver\"]");
        if !self.publishers.is_empty() {
            rules.push(rule("publish", &publish, &["ingress"]));
        }
        grant("publishers", &self.publishers, "[\"read\",\"deliver\",\"publish\"]");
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
            tls: None,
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
    fn the_password_is_not_printed() {
        let security =
            ZenohSecurity { user: Some("u".into()), password: Some("s3cret".into()), ..ZenohSecurity::default() };
        let printed = format!("{security:?}");
        assert!(printed.contains("\"u\"") && !printed.contains("s3cret"), "{printed}");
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
