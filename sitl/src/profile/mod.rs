//! Time-varying plant profiles: actuator effectiveness δ_i^(j)(t) (Eq. 25), disturbances
//! d_i(t), and gusts V_w(t). Each is three expressions in `t` and `i`, or a named preset.

mod expr;
pub mod presets;

pub use expr::{Expr, ExprError};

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
        let constant = match (
            components[0].as_constant(),
            components[1].as_constant(),
            components[2].as_constant(),
        ) {
            (Some(x), Some(y), Some(z)) => Some(Vec3::new(x, y, z)),
            _ => None,
        };
        BoundProfile {
            components,
            constant,
        }
    }

    pub fn texts(&self) -> [&str; 3] {
        [
            self.components[0].text(),
            self.components[1].text(),
            self.components[2].text(),
        ]
    }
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
