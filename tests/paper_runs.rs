//! The paper's Section IV runs reproduce its claims (PAPER.md, "What a correct
//! implementation shows").

mod common;

use common::*;

#[test]
fn controller_20_converges_within_the_papers_times_and_bounds() {
    let r = run(&load("paper-backstepping"));
    let m = &r.metrics;
    assert!(!m.diverged, "{:?}", m.divergence_reason);
    let mu1 = m.mu1_settle_1m_s.expect("μ1 falls below 1 m");
    let mu2 = m.mu2_settle_1m_s.expect("μ2 falls below 1 m");
    assert!(mu1 < 25.0, "μ1 < 1 m only after {mu1} s");
    assert!(mu2 < 10.0, "μ2 < 1 m only after {mu2} s");
    assert!(
        (m.mu1_initial_m - 63.2).abs() < 0.5,
        "μ1(0) = {}",
        m.mu1_initial_m
    );
    for k in 0..3 {
        assert!(
            m.max_abs_force_n[k] <= 300.0,
            "component {k}: {}",
            m.max_abs_force_n[k]
        );
    }
    // Saturation only in the first seconds.
    assert!(m.saturated_until_s.unwrap() < 3.0);
    assert_eq!(
        m.checkpoints.iter().map(|c| c.t_s).collect::<Vec<_>>(),
        vec![1.0, 5.0, 10.0, 20.0, 40.0, 60.0]
    );
}

#[test]
fn controller_26_converges_and_exchange_speeds_up_formation_keeping() {
    let with = run(&load("paper-fault-tolerant")).metrics;
    let without = run(&load("paper-fault-tolerant-no-exchange")).metrics;
    for m in [&with, &without] {
        assert!(!m.diverged, "{}: {:?}", m.scenario, m.divergence_reason);
        assert!(
            m.max_abs_force_n.iter().all(|f| *f <= 300.0),
            "{}: {:?}",
            m.scenario,
            m.max_abs_force_n
        );
    }
    let (mu1, mu2) = (with.mu1_settle_1m_s.unwrap(), with.mu2_settle_1m_s.unwrap());
    assert!(mu1 < 25.0 && mu2 < 10.0, "μ1 settles at {mu1} s, μ2 at {mu2} s");
    // The paper's Fig. 11 claim: without exchange, formation keeping is clearly slower.
    let mu2_without = without.mu2_settle_1m_s.unwrap();
    assert!(
        mu2_without > 2.0 * mu2,
        "μ2 settles at {mu2} s with exchange, {mu2_without} s without"
    );
}

#[test]
fn literal_controller_20_diverges_and_says_so() {
    let s = edited("paper-backstepping", |t| {
        table(t, &["controller"]).insert("variant".into(), "literal".into());
    });
    let m = run(&s).metrics;
    assert!(m.diverged);
    assert!(
        m.divergence_reason.as_deref().unwrap().contains("μ1"),
        "{:?}",
        m.divergence_reason
    );
    assert!(m.mu1_settle_1m_s.is_none());
    // Even diverging, the applied force never leaves the bound.
    assert!(m.max_abs_force_n.iter().all(|f| *f <= 300.0));
}

#[test]
fn free_mass_estimate_diverges_which_is_why_projection_exists() {
    // Erratum E10: without projection and freezing, m̂ crosses zero in the saturated start.
    let s = edited("paper-backstepping", |t| {
        let a = table(t, &["controller", "adaptation"]);
        a.insert("mass_projection".into(), false.into());
        a.insert("freeze_while_saturated".into(), false.into());
    });
    assert!(run(&s).metrics.diverged);
}

#[test]
fn same_seed_same_result_other_seed_other_noise() {
    let s = load("paper-fault-tolerant");
    let opts = |seed| skein::sim::RunOptions {
        seed: Some(seed),
        duration_s: Some(5.0),
        record_trace: false,
    };
    let a = skein::sim::run(&s, &opts(3)).metrics;
    let b = skein::sim::run(&s, &opts(3)).metrics;
    let c = skein::sim::run(&s, &opts(4)).metrics;
    assert_eq!(a, b);
    assert_ne!(a.mu1_final_m, c.mu1_final_m);
}

/// The simulation samples the metrics about the centre it kept from its last tick; at
/// every tick they equal the metrics about the centre sampled afresh from the plan.
#[test]
fn metrics_about_the_kept_centre_are_the_plans() {
    use skein::report::metrics::{self, SampleScratch};
    let s = common::load("paper-fault-tolerant");
    let mut sim = skein::sim::Simulation::new(&s, 1);
    let mut scratch = SampleScratch::default();
    for _ in 0..500 {
        let t = sim.time_s();
        let pos: Vec<_> = (0..sim.len()).map(|i| sim.plant_state(i).pos_neu_m).collect();
        let want = metrics::sample_at(
            t,
            s.plan.centre(t).pos_neu_m,
            &s.plan,
            &s.graph,
            &pos,
            None,
            &mut scratch,
        );
        let (got, min_speed_mps) = sim.sample_metrics();
        assert_eq!(got, want, "t = {t}");
        let slowest = (0..sim.len())
            .map(|i| sim.plant_state(i).vel_neu_mps.norm())
            .fold(f64::INFINITY, f64::min);
        assert_eq!(min_speed_mps, slowest, "t = {t}");
        sim.step();
    }
}
