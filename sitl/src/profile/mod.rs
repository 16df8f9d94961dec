//! Time-varying plant profiles: actuator effectiveness δ_i^(j)(t) (Eq. 25), disturbances
//! d_i(t), and gusts V_w(t). Each is three expressions in `t` and `i`, or a named preset.

mod expr;
pub mod presets;
mod sampler;

pub use sampler::{Interval, ProfileSampler};

pub use expr::{Expr, ExprError, LanePool};

use crate::aircraft::Vec3;

/// Three scalar expressions, one per component.
#[derive(Debug, Clone, PartialEq)]
pub struct VectorProfile {
    components: [Expr; 3],
}

impl VectorProfile {
    /// Parses three expression texts; the error says which component failed.
    pub fn parse(texts: &[String; 3]) -> Result<Self, (usize, ExprError)> {
        let parse = |k: usize| Expr::parse(&texts[k]).map_err(|e| (k, e));
        Ok(Self {
            components: [parse(0)?, parse(1)?, parse(2)?],
        })
    }

    pub fn constant(value: Vec3) -> Self {
        Self {
            components: [
                Expr::constant(value.x),
                Expr::constant(value.y),
                Expr::constant(value.z),
            ],
        }
    }

    /// The profile of vehicle `index_1based`, with `i` folded in.
    pub fn bind_vehicle(&self, index_1based: usize) -> BoundProfile {
        let c = |k: usize| self.components[k].bind_vehicle(index_1based);
        let components = [c(0), c(1), c(2)];
        let constant = constant_of(&components);
        BoundProfile { components, constant }
    }

    pub fn texts(&self) -> [&str; 3] {
        [
            self.components[0].text(),
            self.components[1].text(),
            self.components[2].text(),
        ]
    }
}

/// A profile evaluated for a whole fleet at once (see [`Expr::eval_lanes`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FleetProfile {
    components: [Expr; 3],
    constant: Option<Vec3>,
}

impl FleetProfile {
    /// Values for vehicles `first_1based ..` into `out` (one per vehicle); `scratch` holds
    /// at least `out.len()` numbers.
    /// Returns the piece key (see [`Expr::eval_lanes`]).
    pub fn eval_into(
        &self,
        t_s: f64,
        lanes_i: &[f64],
        out: &mut [Vec3],
        scratch: &mut Vec<f64>,
        pool: &mut LanePool,
    ) -> u64 {
        if let Some(c) = self.constant {
            out.fill(c);
            return 0;
        }
        scratch.resize(lanes_i.len(), 0.0);
        let mut key = 0u64;
        for (j, e) in self.components.iter().enumerate() {
            key = key.rotate_left(21) ^ e.eval_lanes(t_s, lanes_i, scratch, pool);
            for (o, v) in out.iter_mut().zip(scratch.iter()) {
                o[j] = *v;
            }
        }
        key
    }

    pub fn is_constant(&self) -> bool {
        self.constant.is_some()
    }

    /// Its value, when it depends on neither `t` nor `i`.
    pub fn constant(&self) -> Option<Vec3> {
        self.constant
    }
}

impl VectorProfile {
    /// The profile prepared for whole-fleet evaluation.
    pub fn for_fleet(&self) -> FleetProfile {
        let c = |k: usize| self.components[k].folded();
        let components = [c(0), c(1), c(2)];
        let constant = constant_of(&components);
        FleetProfile { components, constant }
    }
}

/// `Some(value)` when none of the components depends on anything.
fn constant_of(components: &[Expr; 3]) -> Option<Vec3> {
    Some(Vec3::new(
        components[0].as_constant()?,
        components[1].as_constant()?,
        components[2].as_constant()?,
    ))
}

/// One vehicle's profile, f(t) only.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundProfile {
    components: [Expr; 3],
    constant: Option<Vec3>,
}

impl BoundProfile {
    #[inline]
    pub fn eval(&self, t_s: f64) -> Vec3 {
        if let Some(c) = self.constant {
            return c;
        }
        Vec3::new(
            self.components[0].eval(t_s, 0.0),
            self.components[1].eval(t_s, 0.0),
            self.components[2].eval(t_s, 0.0),
        )
    }
}
