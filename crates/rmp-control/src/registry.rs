//! Every controller the factory builds, registered once: its kebab-case name, the drive mode it
//! needs, its config type and how it is built. [`crate::factory`], the config file's
//! `[controller.<name>]` sections, their defaults and comments, and the name lists of the
//! command line all read this one table ([`REGISTRY`]).
//!
//! A controller of your own does not need to be registered: the runtime takes any
//! `Box<dyn Controller>`. Registering is what makes it buildable by name from a config file.

use core::marker::PhantomData;

use rmp_model::Parameters;
use serde::de::{DeserializeOwned, DeserializeSeed, IgnoredAny, MapAccess, Visitor};
use serde::{Deserializer, Serialize};

use crate::config::ConfigError;
use crate::controller::Controller;
use crate::external::{External, ExternalConfig, ExternalMode};
use crate::factory::ModeNeeded;
use crate::mpc::balance::{MpcBalance, MpcBalanceConfig};
use crate::mpc::tracker::{MpcTracker, MpcTrackerConfig};
use crate::tractor::lqr::{
    LqrIntegral, LqrIntegralConfig, LqrRegulator, LqrRegulatorConfig, LqrTracker, LqrTrackerConfig,
};
use crate::tractor::recovery::LqrRecoveryConfig;
use crate::trajectory::{Trajectory, TrajectoryConfig};
use crate::unicycle::oriolo::{
    OrioloRegulator, OrioloRegulatorConfig, OrioloTracker, OrioloTrackerConfig,
};
use crate::unicycle::tanner::{TannerRegulator, TannerRegulatorConfig};

/// A controller's config type, registered under a name: what the factory needs to build it
/// from its `[controller.<name>]` section.
pub trait Registered: DeserializeOwned + Serialize + Default {
    /// Kebab-case name (`oriolo-tracker`), the section's name and [`Controller::name`].
    const NAME: &'static str;
    /// The drive mode the controller is designed for.
    const MODE: ModeNeeded;
    /// One line for listings: what the controller does.
    const SUMMARY: &'static str;
    /// The controller with these settings, for the robot `params`.
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError>;
}

/// Builds a controller from its section's TOML text (`None`: defaults) for a robot.
type BuildFn = fn(Option<&str>, &Parameters) -> Result<Box<dyn Controller>, ConfigError>;

/// One entry of the registry: the name, the mode, and the type-erased operations.
#[derive(Clone, Copy)]
pub struct Registration {
    /// Kebab-case name.
    pub name: &'static str,
    /// The drive mode it needs.
    pub mode: ModeNeeded,
    /// What it does, in one line.
    pub summary: &'static str,
    config_type: fn() -> &'static str,
    build: BuildFn,
    defaults: fn() -> toml::Table,
    read_in_file: fn(&str) -> Result<Option<toml::Table>, toml::de::Error>,
}

impl core::fmt::Debug for Registration {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Registration")
            .field("name", &self.name)
            .field("mode", &self.mode)
            .finish_non_exhaustive()
    }
}

impl Registration {
    /// The registration of config type `T`.
    pub const fn of<T: Registered>() -> Self {
        Self {
            name: T::NAME,
            mode: T::MODE,
            summary: T::SUMMARY,
            config_type: core::any::type_name::<T>,
            build: build_from_toml::<T>,
            defaults: default_table::<T>,
            read_in_file: section_in_file::<T>,
        }
    }

    /// The Rust path of its config type (`rmp_control::unicycle::oriolo::OrioloRegulatorConfig`).
    pub fn config_type(&self) -> &'static str {
        (self.config_type)()
    }

    /// Builds the controller from its section's TOML text (`None`: the defaults).
    pub fn build(
        &self,
        toml_text: Option<&str>,
        params: &Parameters,
    ) -> Result<Box<dyn Controller>, ConfigError> {
        (self.build)(toml_text, params)
    }

    /// The default settings as a TOML table (every field).
    pub fn default_table(&self) -> toml::Table {
        (self.defaults)()
    }

    /// Reads this controller's `[controller.<name>]` section out of a whole config file's
    /// text into its typed config (so an error carries the file's own line and column), and
    /// gives it back as a table with every default filled in; `None` when the file has no
    /// such section.
    pub fn read_in_file(&self, config_text: &str) -> Result<Option<toml::Table>, toml::de::Error> {
        (self.read_in_file)(config_text)
    }
}

/// Every controller rmp builds by name. The order is the order of listings.
pub const REGISTRY: &[Registration] = &[
    Registration::of::<OrioloRegulatorConfig>(),
    Registration::of::<TannerRegulatorConfig>(),
    Registration::of::<OrioloTrackerConfig>(),
    Registration::of::<LqrRegulatorConfig>(),
    Registration::of::<LqrTrackerConfig>(),
    Registration::of::<LqrIntegralConfig>(),
    Registration::of::<LqrRecoveryConfig>(),
    Registration::of::<MpcBalanceConfig>(),
    Registration::of::<MpcTrackerConfig>(),
    Registration::of::<ExternalConfig>(),
];

/// The registration called `name`.
pub fn find(name: &str) -> Option<&'static Registration> {
    REGISTRY.iter().find(|r| r.name == name)
}

/// Every registered name, in registry order.
pub const NAMES: [&str; REGISTRY.len()] = {
    let mut names = [""; REGISTRY.len()];
    let mut i = 0;
    while i < REGISTRY.len() {
        names[i] = REGISTRY[i].name;
        i += 1;
    }
    names
};

/// Checks that every `[controller.<name>]` section of a whole config file's text names a
/// registered controller (the error carries the file's line and column and the known names).
pub fn check_section_names(config_text: &str) -> Result<(), toml::de::Error> {
    let de = toml::de::Deserializer::parse(config_text)?;
    let seed = Key {
        key: "controller",
        inner: KnownNames,
    };
    seed.deserialize(de).map(|_| ())
}

/// A table whose keys must all be registered names.
struct KnownNames;

impl<'de> DeserializeSeed<'de> for KnownNames {
    type Value = ();

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for KnownNames {
    type Value = ();

    fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("a table of controller sections")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        while let Some(k) = map.next_key::<String>()? {
            if find(&k).is_none() {
                return Err(serde::de::Error::unknown_field(&k, &NAMES));
            }
            map.next_value::<IgnoredAny>()?;
        }
        Ok(())
    }
}

fn build_from_toml<T: Registered>(
    toml_text: Option<&str>,
    params: &Parameters,
) -> Result<Box<dyn Controller>, ConfigError> {
    let cfg: T = match toml_text {
        None => T::default(),
        Some(text) => toml::from_str(text).map_err(|e| ConfigError::Parse {
            what: T::NAME.to_string(),
            message: e.to_string(),
        })?,
    };
    cfg.build(params).map_err(|e| e.within(T::NAME))
}

fn default_table<T: Registered>() -> toml::Table {
    toml::Table::try_from(T::default()).unwrap_or_default()
}

fn section_in_file<T: Registered>(text: &str) -> Result<Option<toml::Table>, toml::de::Error> {
    let de = toml::de::Deserializer::parse(text)?;
    let seed = Key {
        key: "controller",
        inner: Key {
            key: T::NAME,
            inner: PhantomData::<T>,
        },
    };
    let cfg = seed.deserialize(de)?.flatten();
    Ok(cfg.map(|c| toml::Table::try_from(c).unwrap_or_default()))
}

/// Deserializes the value under one key of a table with `inner` and skips every other key.
struct Key<S> {
    key: &'static str,
    inner: S,
}

impl<'de, S: DeserializeSeed<'de>> DeserializeSeed<'de> for Key<S> {
    type Value = Option<S::Value>;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de, S: DeserializeSeed<'de>> Visitor<'de> for Key<S> {
    type Value = Option<S::Value>;

    fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "a table with an optional `{}`", self.key)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut inner = Some(self.inner);
        let mut out = None;
        while let Some(k) = map.next_key::<String>()? {
            match inner.take() {
                Some(seed) if k == self.key => out = Some(map.next_value_seed(seed)?),
                other => {
                    inner = other;
                    map.next_value::<IgnoredAny>()?;
                }
            }
        }
        Ok(out)
    }
}

/// An `excitation` reference must not ask the robot for more than its pitch envelope
/// ([`Trajectory::check_pitch_envelope`]); other shapes pass.
fn check_pitch_envelope(cfg: &TrajectoryConfig, params: &Parameters) -> Result<(), ConfigError> {
    let tr = Trajectory::new(cfg).map_err(|e| e.within("trajectory"))?;
    tr.check_pitch_envelope(params)
        .map_err(|e| ConfigError::invalid("trajectory", e.to_string()))
}

impl Registered for OrioloRegulatorConfig {
    const NAME: &'static str = "oriolo-regulator";
    const MODE: ModeNeeded = ModeNeeded::Balance;
    const SUMMARY: &'static str =
        "Oriolo et al. posture regulator (dynamic feedback linearisation), balance mode";
    fn build(self, _: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        Ok(Box::new(OrioloRegulator::new(self)?))
    }
}

impl Registered for TannerRegulatorConfig {
    const NAME: &'static str = "tanner-regulator";
    const MODE: ModeNeeded = ModeNeeded::Balance;
    const SUMMARY: &'static str = "Tanner–Kyriakopoulos posture regulator, balance mode";
    fn build(self, _: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        Ok(Box::new(TannerRegulator::new(self)?))
    }
}

impl Registered for OrioloTrackerConfig {
    const NAME: &'static str = "oriolo-tracker";
    const MODE: ModeNeeded = ModeNeeded::Balance;
    const SUMMARY: &'static str =
        "Oriolo et al. trajectory tracker (the thesis' circle by default), balance mode";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        check_pitch_envelope(&self.trajectory, params)?;
        Ok(Box::new(OrioloTracker::new(self)?))
    }
}

impl Registered for LqrRegulatorConfig {
    const NAME: &'static str = "lqr-regulator";
    const MODE: ModeNeeded = ModeNeeded::Tractor;
    const SUMMARY: &'static str = "LQR that balances the body itself at rest, tractor mode";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        Ok(Box::new(LqrRegulator::new(self, params)?))
    }
}

impl Registered for LqrTrackerConfig {
    const NAME: &'static str = "lqr-tracker";
    const MODE: ModeNeeded = ModeNeeded::Tractor;
    const SUMMARY: &'static str = "LQR that balances and tracks a trajectory, tractor mode";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        check_pitch_envelope(&self.trajectory, params)?;
        Ok(Box::new(LqrTracker::new(self, params)?))
    }
}

impl Registered for LqrIntegralConfig {
    const NAME: &'static str = "lqr-integral";
    const MODE: ModeNeeded = ModeNeeded::Tractor;
    const SUMMARY: &'static str = "LQR with integral action on the position, tractor mode";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        Ok(Box::new(LqrIntegral::new(self, params)?))
    }
}

impl Registered for LqrRecoveryConfig {
    const NAME: &'static str = "lqr-recovery";
    const MODE: ModeNeeded = ModeNeeded::Tractor;
    const SUMMARY: &'static str =
        "LQR balance with a bang-bang push-recovery mode on the firmware's ramp, tractor mode";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        Ok(Box::new(crate::tractor::recovery::LqrRecovery::new(
            self, params,
        )?))
    }
}

impl Registered for MpcBalanceConfig {
    const NAME: &'static str = "mpc-balance";
    const MODE: ModeNeeded = ModeNeeded::Tractor;
    const SUMMARY: &'static str = "constrained MPC (clarabel) that balances the body, tractor mode";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        Ok(Box::new(MpcBalance::new(self, params)?))
    }
}

impl Registered for MpcTrackerConfig {
    const NAME: &'static str = "mpc-tracker";
    const MODE: ModeNeeded = ModeNeeded::Balance;
    const SUMMARY: &'static str =
        "constrained MPC (clarabel) trajectory tracker on the unicycle, balance mode";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        check_pitch_envelope(&self.trajectory, params)?;
        Ok(Box::new(MpcTracker::new(self)?))
    }
}

impl Registered for ExternalConfig {
    const NAME: &'static str = "external";
    const MODE: ModeNeeded = ModeNeeded::Either;
    const SUMMARY: &'static str =
        "commands from outside (live teleop, ROS 2 cmd_vel, goals) through the safety filter";
    fn build(self, params: &Parameters) -> Result<Box<dyn Controller>, ConfigError> {
        Ok(Box::new(External::new(
            self,
            ExternalMode::Balance,
            params,
        )?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_each_builds_the_controller_it_names() {
        let p = Parameters::rmp100();
        for (i, r) in REGISTRY.iter().enumerate() {
            assert!(!NAMES[..i].contains(&r.name), "{} twice", r.name);
            assert_eq!(NAMES[i], r.name);
            assert_eq!(r.build(None, &p).unwrap().name(), r.name);
        }
    }

    #[test]
    fn a_section_is_read_in_place_with_its_line() {
        let text = "[run]\nseed = 1\n\n[controller.mpc-tracker]\nhorizon = 12\n\n[controller.lqr-regulator]\nbogus = 1\n";
        let mpc = find("mpc-tracker")
            .unwrap()
            .read_in_file(text)
            .unwrap()
            .unwrap();
        assert_eq!(mpc.get("horizon").and_then(|v| v.as_integer()), Some(12));
        assert!(
            find("oriolo-tracker")
                .unwrap()
                .read_in_file(text)
                .unwrap()
                .is_none()
        );
        let e = find("lqr-regulator")
            .unwrap()
            .read_in_file(text)
            .unwrap_err();
        assert!(e.message().contains("bogus"), "{e}");
        let span = e.span().expect("span");
        assert_eq!(&text[..span.start].matches('\n').count(), &7, "{e}");
    }

    #[test]
    fn an_unknown_section_name_is_an_error_at_its_place() {
        let text = "[run]\nseed = 1\n\n[controller.oriolo-trackr]\nkp = 1\n";
        let e = check_section_names(text).unwrap_err();
        assert!(e.message().contains("oriolo-trackr"), "{e}");
        assert!(e.message().contains("oriolo-tracker"), "{e}");
        assert!(e.span().is_some(), "{e}");
        assert!(check_section_names("[controller.external]\nmax_v = 1.0\n").is_ok());
        assert!(check_section_names("[run]\nseed = 1\n").is_ok());
    }
}
