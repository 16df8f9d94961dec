//! Controller (26) for [`LANES`] vehicles at once, stored by component (structure of
//! arrays), so that the compiler turns the step into vector instructions across vehicles.
//!
//! One vehicle's step is a serial chain (two square roots and a division for β and α, three
//! exponentials for the smoothed sign, the saturation's selects); the lanes' chains are
//! independent, four to an AVX2 register, two registers wide. The neighbour sums r_i,
//! ṙ_i (Eq. 14) are formed per vehicle by the caller, since each reads different
//! neighbours.
//!
//! **Bit for bit the scalar step, by construction.** The kernel is a loop over lanes whose
//! body is the scalar law itself (`law_step`, which [`FaultTolerant::step`] calls too), on
//! lane `l`'s estimates; it is not a second copy of the law. Rust never fuses a multiply
//! and an add on its own, and the sign smoothing's exponential is [`exp_bounded`](crate::control::adaptation::exp_bounded),
//! plain arithmetic rather than a libm call, so the vectorizer may run the loop in vectors
//! without changing a bit. The kernel is compiled for AVX-512, AVX2 and the baseline
//! and picked at run time; tests hold every variant to the scalar step.

use skein_sitl::aircraft::aero::DragPolar;
use skein_sitl::aircraft::lanes::{all_finite, mirror, mirror_all};
use skein_sitl::aircraft::{Plant, WindAxes};

use super::{law_step, FaultTolerant, LawInput, LawState, NominalModel};
use crate::control::adaptation::{SatOnly, SgnOnly, Smoothing, TanhOnly};
use crate::control::{ControlOutput, Estimates, SignSmoothing, TrackingErrors, Vec3};

/// Vehicles per kernel call: the plant's width (two AVX2 registers of f64).
pub const LANES: usize = Plant::LANES;

/// One value per lane.
pub type Lanes = [f64; LANES];

/// One step's inputs for the lanes, by component.
#[derive(Debug, Clone, Copy, Default)]
pub struct LaneInputs {
    pub e1_m: [Lanes; 3],
    pub e2_mps: [Lanes; 3],
    /// r_i and ṙ_i of Eq. (14), summed over each vehicle's neighbours.
    pub r_m: [Lanes; 3],
    pub r_dot_mps: [Lanes; 3],
    /// Measured velocity.
    pub vel_neu_mps: [Lanes; 3],
    /// p̈_i^d.
    pub ref_acc_neu_mps2: [Lanes; 3],
}

impl LaneInputs {
    /// Sets lane `l` from one vehicle's errors, neighbour sums and measured velocity.
    #[inline]
    pub fn set(&mut self, l: usize, errors: &TrackingErrors, sums: (Vec3, Vec3), vel: &Vec3, acc: &Vec3) {
        self.set_measured(l, errors, vel, acc);
        self.set_sums(l, sums);
    }

    /// Sets lane `l`'s own part: its errors, measured velocity and p̈_i^d.
    #[inline]
    pub fn set_measured(&mut self, l: usize, errors: &TrackingErrors, vel: &Vec3, acc: &Vec3) {
        set_lane3(&mut self.e1_m, l, &errors.e1_m);
        set_lane3(&mut self.e2_mps, l, &errors.e2_mps);
        set_lane3(&mut self.vel_neu_mps, l, vel);
        set_lane3(&mut self.ref_acc_neu_mps2, l, acc);
    }

    /// Sets lane `l`'s neighbour sums r_i, ṙ_i (Eq. 14).
    #[inline]
    pub fn set_sums(&mut self, l: usize, (r, r_dot): (Vec3, Vec3)) {
        set_lane3(&mut self.r_m, l, &r);
        set_lane3(&mut self.r_dot_mps, l, &r_dot);
    }

    /// Lane `l`'s tracking errors.
    #[inline(always)]
    pub fn errors(&self, l: usize) -> TrackingErrors {
        TrackingErrors {
            e1_m: lane3(&self.e1_m, l),
            e2_mps: lane3(&self.e2_mps, l),
        }
    }

    #[inline(always)]
    fn lane(&self, l: usize, dt_s: f64) -> LawInput<'static> {
        LawInput {
            dt_s,
            errors: self.errors(l),
            r: lane3(&self.r_m, l),
            r_dot: lane3(&self.r_dot_mps, l),
            vel_neu_mps: lane3(&self.vel_neu_mps, l),
            ref_acc_neu_mps2: lane3(&self.ref_acc_neu_mps2, l),
            envelope: None,
        }
    }
}

/// Lane `l` of a vector stored by component.
#[inline(always)]
fn lane3(x: &[Lanes; 3], l: usize) -> Vec3 {
    Vec3::new(x[0][l], x[1][l], x[2][l])
}

#[inline(always)]
fn set_lane3(x: &mut [Lanes; 3], l: usize, v: &Vec3) {
    for (c, x) in x.iter_mut().enumerate() {
        x[l] = v[c];
    }
}

/// What each controller carries between steps, by component.
#[derive(Debug, Clone, Copy, Default)]
struct Memory {
    m_hat_kg: Lanes,
    theta_hat_n: [Lanes; 3],
    theta_hat0_n: [Lanes; 3],
    d_hat_n: Lanes,
    d_hat0_n: Lanes,
    axes: [Lanes; 4],
    last_lift_n: Lanes,
}

impl Memory {
    /// Lane `l`'s estimates, with the law's drag polar (the same in every lane).
    #[inline(always)]
    fn get(&self, l: usize, polar: DragPolar) -> LawState {
        LawState {
            m_hat_kg: self.m_hat_kg[l],
            theta_hat_n: lane3(&self.theta_hat_n, l),
            theta_hat0_n: lane3(&self.theta_hat0_n, l),
            d_hat_n: self.d_hat_n[l],
            d_hat0_n: self.d_hat0_n[l],
            nominal: NominalModel {
                axes: WindAxes::from_parts([
                    self.axes[0][l],
                    self.axes[1][l],
                    self.axes[2][l],
                    self.axes[3][l],
                ]),
                polar,
                last_lift_n: self.last_lift_n[l],
            },
        }
    }

    #[inline(always)]
    fn set(&mut self, l: usize, state: &LawState) {
        self.m_hat_kg[l] = state.m_hat_kg;
        set_lane3(&mut self.theta_hat_n, l, &state.theta_hat_n);
        set_lane3(&mut self.theta_hat0_n, l, &state.theta_hat0_n);
        self.d_hat_n[l] = state.d_hat_n;
        self.d_hat0_n[l] = state.d_hat0_n;
        for (j, a) in state.nominal.axes.parts().into_iter().enumerate() {
            self.axes[j][l] = a;
        }
        self.last_lift_n[l] = state.nominal.last_lift_n;
    }
}

/// One step's outputs, by component.
#[derive(Debug, Clone, Copy, Default)]
struct Outputs {
    e1_m: [Lanes; 3],
    e2_mps: [Lanes; 3],
    z_mps: [Lanes; 3],
    designed_n: [Lanes; 3],
    applied_n: [Lanes; 3],
    saturated: [bool; LANES],
    stall_guard: [bool; LANES],
}

impl Outputs {
    #[inline(always)]
    fn set(&mut self, l: usize, o: &ControlOutput) {
        set_lane3(&mut self.e1_m, l, &o.errors.e1_m);
        set_lane3(&mut self.e2_mps, l, &o.errors.e2_mps);
        set_lane3(&mut self.z_mps, l, &o.z_mps);
        set_lane3(&mut self.designed_n, l, &o.designed_n);
        set_lane3(&mut self.applied_n, l, &o.applied_n);
        self.saturated[l] = o.saturated;
        self.stall_guard[l] = o.stall_guard;
    }

    fn get(&self, l: usize) -> ControlOutput {
        ControlOutput {
            errors: TrackingErrors {
                e1_m: lane3(&self.e1_m, l),
                e2_mps: lane3(&self.e2_mps, l),
            },
            z_mps: lane3(&self.z_mps, l),
            designed_n: lane3(&self.designed_n, l),
            applied_n: lane3(&self.applied_n, l),
            saturated: self.saturated[l],
            stall_guard: self.stall_guard[l],
        }
    }
}

/// Whether `a` and `b` run the same law with the same settings (their estimates may
/// differ): the condition for sharing a kernel call.
pub fn same_law(a: &FaultTolerant, b: &FaultTolerant) -> bool {
    a.common == b.common && a.options == b.options
}

/// [`LANES`] controllers' estimates and last outputs, kept by component between steps, so
/// that a caller stepping the same vehicles tick after tick moves nothing in and out
/// of the lanes (transposing every vehicle's state at every step cost as much as the
/// kernel). [`Self::load`] and [`Self::store`] move one vehicle in and out.
#[derive(Debug, Clone, Copy, Default)]
pub struct LaneState {
    mem: Memory,
    out: Outputs,
}

impl LaneState {
    /// Takes controller `c`'s estimates into lane `l`.
    pub fn load(&mut self, l: usize, c: &FaultTolerant) {
        self.mem.set(l, &c.state);
    }

    /// Makes lanes `k..` copies of lanes `0..k`, estimates and outputs ([`mirror`]).
    pub fn mirror(&mut self, k: usize) {
        let m = &mut self.mem;
        for x in [
            &mut m.m_hat_kg,
            &mut m.d_hat_n,
            &mut m.d_hat0_n,
            &mut m.last_lift_n,
        ] {
            mirror(x, k);
        }
        mirror_all(&mut m.theta_hat_n, k);
        mirror_all(&mut m.theta_hat0_n, k);
        mirror_all(&mut m.axes, k);
        let o = &mut self.out;
        for x in [
            &mut o.e1_m,
            &mut o.e2_mps,
            &mut o.z_mps,
            &mut o.designed_n,
            &mut o.applied_n,
        ] {
            mirror_all(x, k);
        }
        mirror(&mut o.saturated, k);
        mirror(&mut o.stall_guard, k);
    }

    /// Hands lane `l`'s estimates back to controller `c`.
    pub fn store(&self, l: usize, c: &mut FaultTolerant) {
        c.state = self.mem.get(l, c.state.nominal.polar);
    }

    /// One step of every lane, exactly as [`FaultTolerant::step`] would one by one, with
    /// `law`'s settings (every lane must run the [`same_law`] as `law`; the caller keeps
    /// that fact across steps, since comparing the settings at every step took 6.5 % of
    /// the 1000-vehicle ring's profile).
    pub fn step(&mut self, law: &FaultTolerant, inputs: &LaneInputs, dt_s: f64) {
        dispatch(law, &mut self.mem, inputs, dt_s, &mut self.out);
    }

    /// Lane `l`'s output of the last step.
    pub fn output(&self, l: usize) -> ControlOutput {
        self.out.get(l)
    }

    /// Lane `l`'s applied F of the last step, and whether it was saturated.
    #[inline]
    pub fn applied(&self, l: usize) -> (Vec3, bool) {
        (lane3(&self.out.applied_n, l), self.out.saturated[l])
    }

    /// Whether every lane's estimates (m̂, θ̂, D̂) are finite ([`all_finite`]).
    #[inline]
    pub fn estimates_finite(&self) -> bool {
        let m = &self.mem;
        all_finite([
            &m.m_hat_kg,
            &m.theta_hat_n[0],
            &m.theta_hat_n[1],
            &m.theta_hat_n[2],
            &m.d_hat_n,
        ])
    }

    /// The applied force F of the last step, by component.
    pub fn applied_n(&self) -> &[Lanes; 3] {
        &self.out.applied_n
    }

    /// Lane `l`'s estimates, as [`Controller::estimates`](crate::control::Controller::estimates)
    /// reports them.
    pub fn estimates(&self, l: usize) -> Estimates {
        Estimates {
            xi_n: Vec3::zeros(),
            mass_kg: self.mem.m_hat_kg[l],
            theta_n: lane3(&self.mem.theta_hat_n, l),
            d_hat_n: self.mem.d_hat_n[l],
        }
    }
}

/// Steps `controllers` on `inputs` exactly as [`FaultTolerant::step`] would one by one, and
/// returns their outputs in lane order; `None`, with nothing changed, unless all of them
/// run the [`same_law`] (then step them one by one).
pub fn step(
    controllers: &mut [&mut FaultTolerant; LANES],
    inputs: &LaneInputs,
    dt_s: f64,
) -> Option<[ControlOutput; LANES]> {
    if !controllers.iter().all(|c| same_law(c, controllers[0])) {
        return None;
    }
    let mut lanes = LaneState::default();
    for (l, c) in controllers.iter().enumerate() {
        lanes.load(l, c);
    }
    lanes.step(controllers[0], inputs, dt_s);
    let mut results = [ControlOutput::default(); LANES];
    for (l, (c, result)) in controllers.iter_mut().zip(&mut results).enumerate() {
        lanes.store(l, c);
        *result = lanes.output(l);
    }
    Some(results)
}

fn dispatch(law: &FaultTolerant, mem: &mut Memory, x: &LaneInputs, dt_s: f64, out: &mut Outputs) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has just been shown to support AVX-512F.
            return unsafe { kernel_avx512(law, mem, x, dt_s, out) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has just been shown to support AVX2.
            return unsafe { kernel_avx2(law, mem, x, dt_s, out) };
        }
    }
    kernel(law, mem, x, dt_s, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel_avx512(law: &FaultTolerant, mem: &mut Memory, x: &LaneInputs, dt_s: f64, out: &mut Outputs) {
    kernel(law, mem, x, dt_s, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn kernel_avx2(law: &FaultTolerant, mem: &mut Memory, x: &LaneInputs, dt_s: f64, out: &mut Outputs) {
    kernel(law, mem, x, dt_s, out)
}

/// The lanes' loop, with the sign smoothing's variant fixed outside it.
#[inline(always)]
fn kernel(law: &FaultTolerant, mem: &mut Memory, x: &LaneInputs, dt_s: f64, out: &mut Outputs) {
    match law.options.sign {
        SignSmoothing::Sgn => lanes_with(law, mem, x, dt_s, out, SgnOnly),
        SignSmoothing::Tanh { width_mps } => lanes_with(law, mem, x, dt_s, out, TanhOnly(width_mps)),
        SignSmoothing::Sat { width_mps } => lanes_with(law, mem, x, dt_s, out, SatOnly(width_mps)),
    }
}

/// `law`'s settings with lane `l`'s estimates, through the scalar law.
#[inline(always)]
fn lanes_with(
    law: &FaultTolerant,
    mem: &mut Memory,
    x: &LaneInputs,
    dt_s: f64,
    out: &mut Outputs,
    sign: impl Smoothing,
) {
    let (common, options, polar) = (&law.common, &law.options, law.state.nominal.polar);
    for l in 0..LANES {
        let mut state = mem.get(l, polar);
        let o = law_step(common, options, &mut state, &x.lane(l, dt_s), sign);
        mem.set(l, &state);
        out.set(l, &o);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{
        consensus_terms, AdaptationOptions, CommonConfig, FaultTolerantOptions, ForceBounds, Gains,
        NeighbourErrors, OwnState, Reference, SignSmoothing, StepInput,
    };
    use skein_sitl::aircraft::Airframe;

    /// A deterministic stream in [−1, 1) (xorshift64*).
    struct Stream(u64);

    impl Stream {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
            (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }

        fn vec(&mut self, scale: f64) -> Vec3 {
            Vec3::new(self.next() * scale, self.next() * scale, self.next() * scale)
        }
    }

    fn law(
        sign: SignSmoothing,
        adaptation: AdaptationOptions,
        stall_guard_mps: Option<f64>,
    ) -> FaultTolerant {
        let common = CommonConfig {
            gains: Gains::PAPER,
            bounds: ForceBounds {
                lo_n: Vec3::new(0.0, -30.0, -30.0),
                hi_n: Vec3::new(300.0, 30.0, 30.0),
            },
            airframe: Airframe::PAPER,
            adaptation,
            stall_guard_mps,
        };
        let options = FaultTolerantOptions {
            gamma: Vec3::new(0.5, 0.4, 0.3),
            kappa: 0.2,
            sign,
        };
        FaultTolerant::new(common, options, 2.0, Vec3::new(1.0, 1.5, 2.0), 2.0)
    }

    /// One lane's measured state, reference and neighbours: some fast, some slow (the
    /// low-speed rule and the stall guard), some climbing straight up, some saturated.
    fn case(s: &mut Stream, l: usize) -> (OwnState, Reference, Vec<NeighbourErrors>) {
        let vel = match l % 4 {
            0 => Vec3::new(0.0, 100.0, 0.0) + s.vec(5.0),
            1 => s.vec(3.0),
            2 => Vec3::new(0.0, 0.0, 40.0) + s.vec(1e-3),
            _ => s.vec(80.0),
        };
        let own = OwnState::new(s.vec(50.0), vel);
        // Every third lane sits on its reference, so that its force stays inside the box.
        let far = if l.is_multiple_of(3) { 1e-3 } else { 1.0 };
        let reference = Reference {
            pos_neu_m: own.pos_neu_m + s.vec(20.0 * far),
            vel_neu_mps: vel + s.vec(2.0 * far),
            acc_neu_mps2: s.vec(far),
        };
        let neighbours = (0..l % 3)
            .map(|_| NeighbourErrors {
                weight: 0.5 + s.next().abs(),
                errors: TrackingErrors {
                    e1_m: s.vec(10.0),
                    e2_mps: s.vec(2.0),
                },
            })
            .collect();
        (own, reference, neighbours)
    }

    /// Lane `l`'s inputs as the simulation forms them.
    fn set_case(
        inputs: &mut LaneInputs,
        l: usize,
        own: &OwnState,
        reference: &Reference,
        neighbours: &[NeighbourErrors],
    ) {
        let errors = TrackingErrors::new(own, reference);
        inputs.set(
            l,
            &errors,
            consensus_terms(&errors, neighbours),
            &own.vel_neu_mps,
            &reference.acc_neu_mps2,
        );
    }

    /// Runs `steps` steps of [`LANES`] controllers through the lanes and one by one, with
    /// `kernel` as the lanes' kernel, and demands the same bits throughout.
    fn agree(template: &FaultTolerant, seed: u64, steps: usize) {
        let mut s = Stream(seed);
        let mut scalar: Vec<FaultTolerant> = (0..LANES)
            .map(|l| {
                let mut c = template.clone();
                c.state.m_hat_kg += 0.1 * l as f64;
                c.state.d_hat_n += 0.05 * l as f64;
                c
            })
            .collect();
        let mut laned = scalar.clone();
        let (mut seen_saturated, mut seen_guard) = ([false; 2], false);
        for _ in 0..steps {
            let mut inputs = LaneInputs::default();
            let mut expected = Vec::new();
            for (l, c) in scalar.iter_mut().enumerate() {
                let (own, reference, neighbours) = case(&mut s, l);
                let input = StepInput {
                    dt_s: 1e-3,
                    own,
                    reference,
                    neighbours: &neighbours,
                    envelope: None,
                };
                expected.push(c.step(&input));
                set_case(&mut inputs, l, &own, &reference, &neighbours);
            }
            let mut it = laned.iter_mut();
            let mut refs: [&mut FaultTolerant; LANES] = std::array::from_fn(|_| it.next().unwrap());
            let got = step(&mut refs, &inputs, 1e-3).expect("one law");
            for l in 0..LANES {
                seen_saturated[usize::from(expected[l].saturated)] = true;
                seen_guard |= expected[l].stall_guard;
                assert_eq!(format!("{:?}", got[l]), format!("{:?}", expected[l]), "lane {l}");
                assert_eq!(format!("{:?}", laned[l]), format!("{:?}", scalar[l]), "lane {l}");
            }
        }
        // Both sides of every select were taken: saturated and free lanes, estimates that
        // moved, and (where the guard is on) the stall guard.
        assert!(seen_saturated[0] && seen_saturated[1], "{seen_saturated:?}");
        assert!(scalar
            .iter()
            .any(|c| c.state.theta_hat_n != template.state.theta_hat_n));
        if template.common.stall_guard_mps.is_some() {
            assert!(seen_guard, "the stall guard never acted");
        }
    }

    #[test]
    fn lanes_are_the_scalar_step_bit_for_bit() {
        let adaptation = AdaptationOptions::default();
        for sign in [
            SignSmoothing::Sgn,
            SignSmoothing::Tanh { width_mps: 0.05 },
            SignSmoothing::Sat { width_mps: 0.05 },
        ] {
            agree(&law(sign, adaptation, None), 7, 50);
        }
        let tanh = SignSmoothing::Tanh { width_mps: 0.1 };
        agree(&law(tanh, adaptation, Some(10.0)), 11, 50);
        let leaky = AdaptationOptions {
            mass_bounds_kg: None,
            freeze_while_saturated: false,
            hold_while_xi_decays: false,
            see_delivered_force: false,
            leakage_sigma: 0.3,
            dead_zone_mps: 0.5,
        };
        agree(&law(tanh, leaky, Some(10.0)), 13, 50);
    }

    #[test]
    fn every_compiled_kernel_agrees_with_the_baseline() {
        let template = law(
            SignSmoothing::Tanh { width_mps: 0.05 },
            AdaptationOptions::default(),
            Some(10.0),
        );
        let mut s = Stream(3);
        let mut inputs = LaneInputs::default();
        for l in 0..LANES {
            let (own, reference, neighbours) = case(&mut s, l);
            set_case(&mut inputs, l, &own, &reference, &neighbours);
        }
        let mut mem = Memory::default();
        for l in 0..LANES {
            mem.m_hat_kg[l] = 2.0;
            mem.axes[2][l] = 1.0;
            mem.axes[0][l] = 1.0;
        }
        let mut base = (mem, Outputs::default());
        kernel(&template, &mut base.0, &inputs, 1e-3, &mut base.1);
        #[cfg(target_arch = "x86_64")]
        {
            let mut variants: Vec<(Memory, Outputs)> = Vec::new();
            if std::arch::is_x86_feature_detected!("avx512f") {
                let mut v = (mem, Outputs::default());
                // SAFETY: the CPU has just been shown to support AVX-512F.
                unsafe { kernel_avx512(&template, &mut v.0, &inputs, 1e-3, &mut v.1) };
                variants.push(v);
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                let mut v = (mem, Outputs::default());
                // SAFETY: the CPU has just been shown to support AVX2.
                unsafe { kernel_avx2(&template, &mut v.0, &inputs, 1e-3, &mut v.1) };
                variants.push(v);
            }
            for v in variants {
                assert_eq!(format!("{:?}", v), format!("{:?}", base));
            }
        }
        assert!(base.1.applied_n.iter().flatten().all(|f| f.is_finite()));
    }

    #[test]
    fn lanes_refuse_mixed_settings_and_change_nothing() {
        let a = law(SignSmoothing::Sgn, AdaptationOptions::default(), None);
        let b = law(
            SignSmoothing::Tanh { width_mps: 0.05 },
            AdaptationOptions::default(),
            None,
        );
        let mut cs: Vec<FaultTolerant> = (0..LANES)
            .map(|l| if l == 5 { b.clone() } else { a.clone() })
            .collect();
        let before = format!("{cs:?}");
        let mut it = cs.iter_mut();
        let mut refs: [&mut FaultTolerant; LANES] = std::array::from_fn(|_| it.next().unwrap());
        let mut inputs = LaneInputs::default();
        inputs.e1_m[0] = [5.0; LANES];
        assert!(step(&mut refs, &inputs, 1e-3).is_none());
        assert_eq!(format!("{cs:?}"), before);
    }
}
