//! Checkpoint formats 2 to 4, whose snapshot held the config as bincode of the config structs
//! of their day, and their one conversion to today's snapshot.
//!
//! bincode writes values field after field with no names and no types, so an old config can
//! only be read knowing its layout. Rather than a frozen copy of every config struct per
//! format, each layout is written down once, as the ordered list of its keys and their kinds
//! ([`layout`]). [`LegacyConfig`] reads a config by that list into a TOML table and hands its
//! text to the reader of format 5's TOML text ([`super::config_text::from_text`]): a key added
//! to the config since then takes its default, as in a format-5 checkpoint, and a key that an
//! old format lacked is given the value that format implied ([`implied`]). Only a key renamed
//! or removed from the config would need a change here.

use super::PolicySnapshot;
use crate::normalizer::RunningNorm;
use serde::de::{self, DeserializeSeed, Deserializer, EnumAccess, SeqAccess, VariantAccess};
use serde::{Deserialize, de::Visitor};
use toml::{Table, Value};

/// The variants of the config's enums, in declaration order (bincode stores the index).
const ACTION_MODES: &[&str] = &["residual", "vanilla", "vanilla_tanh", "prior_only"];
const NET_INITS: &[&str] = &["he_uniform", "orthogonal"];
const CONTACTS: &[&str] = &["pyramidal", "elliptic", "elliptic_high_impratio"];
const NORM_UPDATES: &[&str] = &["per_batch", "per_step"];
const PRECISIONS: &[&str] = &["f64", "f32"];

/// The kind of one stored config value.
#[derive(Debug, Clone, Copy)]
enum Kind {
    F64,
    /// An unsigned integer (`usize`, `u64`).
    Int,
    Bool,
    Str,
    /// A list of unsigned integers (`Vec<usize>`).
    Ints,
    /// A fixed-size array of `f64` (`[f64; N]`, stored without its length).
    F64s(usize),
    /// A unit-variant enum with these TOML names.
    Enum(&'static [&'static str]),
}

/// The keys of the config of format `version` (2, 3 or 4), in the order they are stored.
fn layout(version: u32) -> Vec<(&'static str, Kind)> {
    use Kind::*;
    let mut keys = vec![
        ("sim.model", Str),
        ("sim.timestep", F64),
        ("sim.frame_skip", Int),
        ("sim.episode_steps", Int),
        ("sim.kp", F64),
        ("sim.kd", F64),
        ("sim.gravity", F64),
        ("sim.friction", F64),
        ("sim.contact", Enum(CONTACTS)),
        ("sim.solver_iterations", Int),
        ("sim.reset_noise", F64),
        ("prior.frequency", F64),
        ("prior.a_hip", F64),
        ("prior.a_thigh", F64),
        ("prior.a_calf", F64),
        ("prior.psi_thigh", F64),
        ("prior.psi_calf", F64),
        ("prior.neutral", F64s(3)),
        ("prior.abduction_sign", F64s(4)),
        ("policy.mode", Enum(ACTION_MODES)),
        ("policy.alpha", F64),
        ("policy.hidden", Ints),
        ("policy.init_log_std", F64),
        ("policy.phase_in_state", Bool),
        ("policy.init", Enum(NET_INITS)),
        ("reward.velocity_weight", F64),
        ("reward.target_velocity", F64),
        ("reward.velocity_sigma", F64),
        ("reward.alive_bonus", F64),
        ("trpo.max_kl", F64),
        ("trpo.gamma", F64),
        ("trpo.lambda", F64),
        ("trpo.cg_iterations", Int),
        ("trpo.cg_damping", F64),
        ("trpo.line_search_steps", Int),
        ("trpo.batch_steps", Int),
        ("trpo.iterations", Int),
        ("trpo.normalize_advantages", Bool),
        ("trpo.fisher_subsample", Int),
        ("trpo.kl_mean_over_action_dims", Bool),
        ("trpo.line_search_shrink", F64),
        ("value.hidden", Ints),
        ("value.learning_rate", F64),
        ("value.epochs", Int),
        ("value.minibatch", Int),
        ("value.init", Enum(NET_INITS)),
        ("obs_norm.enabled", Bool),
        ("obs_norm.clip", F64),
    ];
    if version >= 3 {
        keys.push(("obs_norm.update", Enum(NORM_UPDATES)));
    }
    keys.extend([("run.seed", Int), ("run.checkpoint_every", Int)]);
    if version >= 4 {
        keys.extend([
            ("actor.envs", Int),
            ("learner.value_fit_precision", Enum(PRECISIONS)),
        ]);
    }
    keys
}

/// What format `version` did for the keys it did not store: format 2's normalizer changed
/// once per batch; formats 2 and 3 ran one environment per actor and fitted the value net in
/// f64.
fn implied(version: u32) -> Vec<(&'static str, Value)> {
    let mut keys = Vec::new();
    if version < 3 {
        keys.push(("obs_norm.update", Value::from("per_batch")));
    }
    if version < 4 {
        keys.push(("actor.envs", Value::Integer(1)));
        keys.push(("learner.value_fit_precision", Value::from("f64")));
    }
    keys
}

/// Sets `key` ("section.field") in `table`.
fn set(table: &mut Table, key: &str, value: Value) {
    let (section, field) = key.split_once('.').expect("keys are section.field");
    if let Value::Table(t) = table
        .entry(section)
        .or_insert_with(|| Value::Table(Table::new()))
    {
        t.insert(field.to_owned(), value);
    }
}

/// The config of a format-`V` snapshot, read by [`layout`]`(V)` and converted to today's.
pub(super) struct LegacyConfig<const V: u32>(crate::config::Config);

impl<'de, const V: u32> Deserialize<'de> for LegacyConfig<V> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let keys = layout(V);
        let table = d.deserialize_tuple(keys.len(), ConfigVisitor(keys))?;
        let mut table = table;
        for (key, value) in implied(V) {
            set(&mut table, key, value);
        }
        let text = toml::to_string(&table).map_err(de::Error::custom)?;
        super::config_text::from_text(&text)
            .map(Self)
            .map_err(de::Error::custom)
    }
}

struct ConfigVisitor(Vec<(&'static str, Kind)>);

impl<'de> Visitor<'de> for ConfigVisitor {
    type Value = Table;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "a config of {} values", self.0.len())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Table, A::Error> {
        let mut table = Table::new();
        for (key, kind) in self.0 {
            let value = seq
                .next_element_seed(kind)?
                .ok_or_else(|| de::Error::custom(format!("embedded config: `{key}` missing")))?;
            set(&mut table, key, value);
        }
        Ok(table)
    }
}

fn int<E: de::Error>(v: u64) -> Result<Value, E> {
    i64::try_from(v)
        .map(Value::Integer)
        .map_err(|_| E::custom(format!("embedded config: integer {v} too large for TOML")))
}

impl<'de> DeserializeSeed<'de> for Kind {
    type Value = Value;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        Ok(match self {
            Kind::F64 => Value::Float(f64::deserialize(d)?),
            Kind::Int => int(u64::deserialize(d)?)?,
            Kind::Bool => Value::Boolean(bool::deserialize(d)?),
            Kind::Str => Value::String(String::deserialize(d)?),
            Kind::Ints => Value::Array(
                Vec::<u64>::deserialize(d)?
                    .into_iter()
                    .map(int)
                    .collect::<Result<_, _>>()?,
            ),
            Kind::F64s(n) => d.deserialize_tuple(n, F64sVisitor(n))?,
            Kind::Enum(names) => d.deserialize_enum("", names, EnumVisitor(names))?,
        })
    }
}

struct F64sVisitor(usize);

impl<'de> Visitor<'de> for F64sVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{} numbers", self.0)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::with_capacity(self.0);
        for i in 0..self.0 {
            let x: f64 = seq
                .next_element()?
                .ok_or_else(|| de::Error::invalid_length(i, &self))?;
            out.push(Value::Float(x));
        }
        Ok(Value::Array(out))
    }
}

struct EnumVisitor(&'static [&'static str]);

impl<'de> Visitor<'de> for EnumVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "one of {:?}", self.0)
    }

    fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<Value, A::Error> {
        let (index, variant): (u32, _) = data.variant()?;
        variant.unit_variant()?;
        self.0
            .get(index as usize)
            .map(|&name| Value::from(name))
            .ok_or_else(|| de::Error::custom(format!("variant {index} of {:?}", self.0)))
    }
}

/// A format-`V` snapshot (2, 3 or 4): today's but for its config.
#[derive(Deserialize)]
pub(super) struct LegacySnapshot<const V: u32> {
    config: LegacyConfig<V>,
    iteration: u64,
    env_steps: u64,
    policy_params: Vec<f64>,
    obs_norm: RunningNorm,
}

impl<const V: u32> From<LegacySnapshot<V>> for PolicySnapshot {
    fn from(s: LegacySnapshot<V>) -> Self {
        Self {
            config: s.config.0,
            iteration: s.iteration,
            env_steps: s.env_steps,
            policy_params: s.policy_params,
            obs_norm: s.obs_norm,
        }
    }
}

/// Test support: `config` written as format `version` wrote its config, by [`layout`]
/// (keys added since then are left out), so that tests can make old checkpoints from
/// today's config.
#[cfg(test)]
pub(super) struct WriteLegacy<'a>(pub u32, pub &'a crate::config::Config);

#[cfg(test)]
impl serde::Serialize for WriteLegacy<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::{Error, SerializeTuple};
        let table: Table = toml::Table::try_from(self.1).map_err(S::Error::custom)?;
        let keys = layout(self.0);
        let mut t = s.serialize_tuple(keys.len())?;
        for (key, kind) in keys {
            let (section, field) = key.split_once('.').expect("section.field");
            let v = &table[section][field];
            match kind {
                Kind::F64 => t.serialize_element(&v.as_float().expect(key))?,
                Kind::Int => t.serialize_element(&(v.as_integer().expect(key) as u64))?,
                Kind::Bool => t.serialize_element(&v.as_bool().expect(key))?,
                Kind::Str => t.serialize_element(v.as_str().expect(key))?,
                Kind::Ints => {
                    let xs: Vec<u64> = v
                        .as_array()
                        .expect(key)
                        .iter()
                        .map(|x| x.as_integer().expect(key) as u64)
                        .collect();
                    t.serialize_element(&xs)?
                }
                Kind::F64s(n) => {
                    let xs: Vec<f64> = v
                        .as_array()
                        .expect(key)
                        .iter()
                        .map(|x| x.as_float().expect(key))
                        .collect();
                    assert_eq!(xs.len(), n, "{key}");
                    t.serialize_element(&FixedF64s(&xs))?
                }
                Kind::Enum(names) => {
                    let name = v.as_str().expect(key);
                    let i = names.iter().position(|&n| n == name).expect(key);
                    t.serialize_element(&Variant(i as u32, names[i]))?
                }
            }
        }
        t.end()
    }
}

/// `[f64; N]` as serde writes it: a tuple, no length.
#[cfg(test)]
struct FixedF64s<'a>(&'a [f64]);

#[cfg(test)]
impl serde::Serialize for FixedF64s<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(self.0.len())?;
        for x in self.0 {
            t.serialize_element(x)?;
        }
        t.end()
    }
}

/// A unit variant by its index, as bincode stores it.
#[cfg(test)]
struct Variant(u32, &'static str);

#[cfg(test)]
impl serde::Serialize for Variant {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_unit_variant("", self.0, self.1)
    }
}
