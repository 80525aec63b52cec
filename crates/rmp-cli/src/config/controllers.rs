//! The `[controller.<name>]` sections, typed: every section in a file is read into its
//! controller's config struct (rmp-control), whether that controller runs or not.
//!
//! The whole [`super::Config`] keeps the sections as TOML tables (the factory builds the active
//! controller from one), so on their own a typo in an inactive section, an unknown controller
//! name or a wrong type would pass unseen, and an error inside a section would point into a
//! re-serialised copy of it. Reading the file's text once more into [`ControllerSections`]
//! puts serde's error on the original text: file, line, column and the dotted field.
//!
//! A controller added to the factory needs a field here; a test checks the names agree with
//! [`rmp_control::factory::CONTROLLER_NAMES`].

use rmp_control::mpc::balance::MpcBalanceConfig;
use rmp_control::mpc::tracker::MpcTrackerConfig;
use rmp_control::tractor::lqr::{LqrIntegralConfig, LqrRegulatorConfig, LqrTrackerConfig};
use rmp_control::unicycle::oriolo::{OrioloRegulatorConfig, OrioloTrackerConfig};
use rmp_control::unicycle::tanner::TannerRegulatorConfig;
use serde::{Deserialize, Serialize};

/// Every controller's section, each optional; an unknown section name is an error.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSections {
    /// `[controller.oriolo-regulator]`.
    #[serde(rename = "oriolo-regulator", skip_serializing_if = "Option::is_none")]
    pub oriolo_regulator: Option<OrioloRegulatorConfig>,
    /// `[controller.tanner-regulator]`.
    #[serde(rename = "tanner-regulator", skip_serializing_if = "Option::is_none")]
    pub tanner_regulator: Option<TannerRegulatorConfig>,
    /// `[controller.oriolo-tracker]`.
    #[serde(rename = "oriolo-tracker", skip_serializing_if = "Option::is_none")]
    pub oriolo_tracker: Option<OrioloTrackerConfig>,
    /// `[controller.lqr-regulator]`.
    #[serde(rename = "lqr-regulator", skip_serializing_if = "Option::is_none")]
    pub lqr_regulator: Option<LqrRegulatorConfig>,
    /// `[controller.lqr-tracker]`.
    #[serde(rename = "lqr-tracker", skip_serializing_if = "Option::is_none")]
    pub lqr_tracker: Option<LqrTrackerConfig>,
    /// `[controller.lqr-integral]`.
    #[serde(rename = "lqr-integral", skip_serializing_if = "Option::is_none")]
    pub lqr_integral: Option<LqrIntegralConfig>,
    /// `[controller.mpc-balance]`.
    #[serde(rename = "mpc-balance", skip_serializing_if = "Option::is_none")]
    pub mpc_balance: Option<MpcBalanceConfig>,
    /// `[controller.mpc-tracker]`.
    #[serde(rename = "mpc-tracker", skip_serializing_if = "Option::is_none")]
    pub mpc_tracker: Option<MpcTrackerConfig>,
    /// `[controller.external]`.
    #[serde(rename = "external", skip_serializing_if = "Option::is_none")]
    pub external: Option<rmp_control::external::ExternalConfig>,
}

/// The part of a config file this module reads; every other table is ignored here.
#[derive(Debug, Default, Deserialize)]
struct SectionsOnly {
    #[serde(default)]
    controller: ControllerSections,
}

impl ControllerSections {
    /// Reads the `[controller.*]` sections of a whole config text.
    pub fn from_config_text(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str::<SectionsOnly>(text).map(|d| d.controller)
    }

    /// Every controller with its default settings.
    pub fn all_defaults() -> Self {
        Self {
            oriolo_regulator: Some(Default::default()),
            tanner_regulator: Some(Default::default()),
            oriolo_tracker: Some(Default::default()),
            lqr_regulator: Some(Default::default()),
            lqr_tracker: Some(Default::default()),
            lqr_integral: Some(Default::default()),
            mpc_balance: Some(Default::default()),
            mpc_tracker: Some(Default::default()),
            external: Some(Default::default()),
        }
    }

    /// The sections as TOML, by controller name (defaults filled in).
    pub fn to_tables(&self) -> toml::Table {
        toml::Table::try_from(self).unwrap_or_default()
    }
}

/// The default settings of controller `name` as a TOML table (`None`: unknown name).
pub fn default_table(name: &str) -> Option<toml::Table> {
    match ControllerSections::all_defaults().to_tables().remove(name) {
        Some(toml::Value::Table(t)) => Some(t),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_factory_controller_has_a_typed_section_and_no_other() {
        let tables = ControllerSections::all_defaults().to_tables();
        let mut names: Vec<&str> = tables.keys().map(String::as_str).collect();
        let mut want = rmp_control::factory::CONTROLLER_NAMES.to_vec();
        names.sort_unstable();
        want.sort_unstable();
        assert_eq!(names, want);
    }

    #[test]
    fn unknown_sections_and_fields_are_errors_at_their_place() {
        let e =
            ControllerSections::from_config_text("[run]\nseed = 2\n\n[controller.bogus]\nx = 1\n")
                .unwrap_err();
        assert!(e.message().contains("bogus"), "{e}");
        assert!(e.span().is_some());
        let e = ControllerSections::from_config_text("[controller.mpc-balance]\nhorizn = 3\n")
            .unwrap_err();
        assert!(e.message().contains("horizn"), "{e}");
    }
}
