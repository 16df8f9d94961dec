//! Builds a vehicle's controller from its law's settings: one factory for the headless
//! simulator and the live bridge, so both fly the same controller from the same scenario.

use super::{
    Backstepping, BacksteppingVariant, CommonConfig, Controller, FaultTolerant, FaultTolerantOptions, Vec3,
};

/// Which law every vehicle runs, with its own settings.
#[derive(Debug, Clone, PartialEq)]
pub enum LawConfig {
    /// Controller (20).
    Backstepping {
        variant: BacksteppingVariant,
        xi0_n: Vec3,
    },
    /// Controller (26).
    FaultTolerant {
        options: FaultTolerantOptions,
        theta0_n: Vec3,
    },
}

/// A vehicle's controller under `law` with `common` settings, starting from its mass
/// estimate m̂(0) and, for (26), its d̂(0).
pub fn controller(law: &LawConfig, common: CommonConfig, mass_estimate_kg: f64, d_hat0_n: f64) -> Controller {
    match law {
        LawConfig::Backstepping { variant, xi0_n } => {
            Controller::Backstepping(Backstepping::new(common, *variant, mass_estimate_kg, *xi0_n))
        }
        LawConfig::FaultTolerant { options, theta0_n } => Controller::FaultTolerant(FaultTolerant::new(
            common,
            *options,
            mass_estimate_kg,
            *theta0_n,
            d_hat0_n,
        )),
    }
}
