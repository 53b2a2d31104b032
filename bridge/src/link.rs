//! The Zenoh side: the session's config (TCP only, no multicast scouting, a short
//! lease so that a dead or partitioned host is noticed within seconds, user/password
//! authentication) and the key expressions of one link.

use crate::auth::Credentials;
use std::path::Path;

/// Key of the weights (learner → hosts; also a queryable answering the latest).
pub const KEY_WEIGHTS: &str = "go1trpo/link/weights";
/// Key of the run's config (a queryable on the learner's side).
pub const KEY_CONFIG: &str = "go1trpo/link/config";
/// Every host's chunks and heartbeats.
pub const KEY_HOSTS: &str = "go1trpo/link/host/*/*";

/// Key of host `host`'s messages of kind `what` (`chunk` or `beat`).
pub fn host_key(host: u16, what: &str) -> String {
    format!("go1trpo/link/host/{host}/{what}")
}

/// Host id and kind of a key under [`KEY_HOSTS`].
pub fn parse_host_key(key: &str) -> Option<(u16, &str)> {
    let rest = key.strip_prefix("go1trpo/link/host/")?;
    let (host, what) = rest.split_once('/')?;
    Some((host.parse().ok()?, what))
}

/// Failures setting up the link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("zenoh config {key}: {detail}")]
    Config { key: &'static str, detail: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// A session's lease: a link silent this long is closed (keep-alives every lease/4).
pub const LEASE_MS: u64 = 3000;

/// Which end of the link.
pub enum End<'a> {
    /// The learner's host: listens on `endpoint`, admits the entries of `dictionary`.
    Listen {
        endpoint: &'a str,
        dictionary: &'a Path,
    },
    /// An actor host: connects to `endpoint` (retrying for ever) with `credentials`
    /// (none: connect unauthenticated, which a listener with a dictionary refuses).
    Connect {
        endpoint: &'a str,
        credentials: Option<&'a Credentials>,
    },
}

fn json(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

/// The Zenoh config of one end.
pub fn config(end: &End) -> Result<zenoh::Config, LinkError> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &'static str, value: String| {
        c.insert_json5(key, &value).map_err(|e| LinkError::Config {
            key,
            detail: e.to_string(),
        })
    };
    set("mode", json("peer"))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("transport/link/tx/lease", LEASE_MS.to_string())?;
    match end {
        End::Listen {
            endpoint,
            dictionary,
        } => {
            set("listen/endpoints", format!("[{}]", json(endpoint)))?;
            set(
                "transport/auth/usrpwd/dictionary_file",
                json(&dictionary.to_string_lossy()),
            )?;
        }
        End::Connect {
            endpoint,
            credentials,
        } => {
            set("listen/endpoints", "[]".into())?;
            set("connect/endpoints", format!("[{}]", json(endpoint)))?;
            set("connect/timeout_ms", "-1".into())?;
            set("connect/exit_on_failure", "false".into())?;
            set(
                "connect/retry",
                "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }".into(),
            )?;
            if let Some(cr) = credentials {
                set("transport/auth/usrpwd/user", json(&cr.user))?;
                set("transport/auth/usrpwd/password", json(&cr.password))?;
            }
        }
    }
    Ok(c)
}

/// Opens a session with `config`.
pub fn open(config: zenoh::Config) -> Result<zenoh::Session, LinkError> {
    use zenoh::Wait;
    zenoh::open(config)
        .wait()
        .map_err(|e| LinkError::Zenoh(e.to_string()))
}

/// The log filter of the bridge: info, Zenoh's own lines from warnings up, and the
/// listener's handshake failures (a refused peer: "Invalid user", "Invalid password",
/// "Expected extension") which Zenoh logs at debug.
pub const LOG_FILTER: &str =
    "info,zenoh=warn,zenoh_transport=warn,zenoh_transport::unicast::establishment::accept=debug";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_keys_read_back_and_foreign_ones_do_not() {
        assert_eq!(parse_host_key(&host_key(7, "chunk")), Some((7, "chunk")));
        assert_eq!(parse_host_key("go1trpo/link/host/x/chunk"), None);
        assert_eq!(parse_host_key("go1trpo/link/weights"), None);
    }

    #[test]
    fn both_ends_make_valid_configs() {
        let cr = Credentials {
            user: "u".into(),
            password: "p".into(),
        };
        config(&End::Listen {
            endpoint: "tcp/127.0.0.1:0",
            dictionary: Path::new("d"),
        })
        .unwrap();
        config(&End::Connect {
            endpoint: "tcp/127.0.0.1:7447",
            credentials: Some(&cr),
        })
        .unwrap();
    }
}
