//! The field checks every validation step shares: each names the file and the field it
//! rejects, and says why.

use skein_sitl::profile::{presets, VectorProfile};

use super::raw::RawProfile;
use super::ScenarioError;
use crate::control::Vec3;

type Result<T> = std::result::Result<T, ScenarioError>;

/// Collects the file name so each check only says field and reason.
pub(super) struct Checker<'a> {
    pub(super) file: &'a str,
}

impl Checker<'_> {
    pub(super) fn err(&self, field: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
        ScenarioError {
            file: self.file.to_string(),
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub(super) fn finite(&self, field: &str, x: f64) -> Result<f64> {
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(field, format!("{x} is not a finite number")))
        }
    }

    pub(super) fn positive(&self, field: &str, x: f64) -> Result<f64> {
        self.finite(field, x)?;
        if x > 0.0 {
            self.at_most_its_range(field, x)
        } else {
            Err(self.err(field, format!("{x} must be > 0")))
        }
    }

    pub(super) fn non_negative(&self, field: &str, x: f64) -> Result<f64> {
        self.finite(field, x)?;
        if x >= 0.0 {
            self.at_most_its_range(field, x)
        } else {
            Err(self.err(field, format!("{x} must be ≥ 0")))
        }
    }

    /// `x`, unless `field` has a documented range ([`super::work::RANGES`]) it exceeds.
    fn at_most_its_range(&self, field: &str, x: f64) -> Result<f64> {
        match super::work::range_of(field) {
            Some((hi, unit)) if x > hi => Err(self.err(field, format!("{x} {unit} is beyond {hi} {unit}"))),
            _ => Ok(x),
        }
    }

    pub(super) fn vec3(&self, field: &str, v: [f64; 3]) -> Result<Vec3> {
        for (k, x) in v.iter().enumerate() {
            self.finite(&format!("{field}[{k}]"), *x)?;
        }
        Ok(Vec3::from(v))
    }

    pub(super) fn profile(
        &self,
        field: &str,
        raw: Option<&RawProfile>,
        table: &[(&'static str, [&'static str; 3], &'static str)],
    ) -> Result<VectorProfile> {
        let texts = match raw {
            None => presets::find(table, "none").expect("every table has `none`"),
            Some(RawProfile::Preset(name)) => presets::find(table, name).ok_or_else(|| {
                self.err(
                    field,
                    format!(
                        "unknown preset `{name}` (known: {})",
                        presets::names(table).join(", ")
                    ),
                )
            })?,
            Some(RawProfile::Expressions(texts)) => texts.clone(),
        };
        VectorProfile::parse(&texts).map_err(|(k, e)| self.err(format!("{field}[{k}]"), e.to_string()))
    }
}
