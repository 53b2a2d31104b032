//! How a checkpoint holds its config: as the TOML text of a config file, read back by the
//! rules of a config file ([`Config::parse_toml`]), so a key added to the config since the
//! checkpoint was written takes its default and changes neither the format nor the reader.
//! Used as `#[serde(with = "config_text")]` on the config field of a snapshot.

use crate::config::{Config, ConfigError};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::path::Path;

/// Why the embedded config could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigTextError {
    #[error("embedded config: cannot write it as TOML: {0}")]
    Write(#[from] toml::ser::Error),
    /// The text is not a config by the rules of a config file (`message` says why).
    #[error("embedded config (TOML): {message}")]
    Read { message: String },
}

/// The config's TOML text.
pub fn to_text(cfg: &Config) -> Result<String, ConfigTextError> {
    Ok(toml::to_string(cfg)?)
}

/// The config of TOML text by the rules of a config file (not validated: see
/// [`Config::validate`]).
pub fn from_text(text: &str) -> Result<Config, ConfigTextError> {
    Config::parse_toml(text, Path::new("embedded in the checkpoint")).map_err(|e| {
        let message = match e {
            ConfigError::Parse { message, .. } => message,
            other => other.to_string(),
        };
        ConfigTextError::Read { message }
    })
}

pub fn serialize<S: Serializer>(cfg: &Config, s: S) -> Result<S::Ok, S::Error> {
    to_text(cfg)
        .map_err(serde::ser::Error::custom)?
        .serialize(s)
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Config, D::Error> {
    let text = String::deserialize(d)?;
    from_text(&text).map_err(serde::de::Error::custom)
}
