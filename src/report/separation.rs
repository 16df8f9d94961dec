//! What the safety filter did and how close the vehicles came (issue #18): per vehicle,
//! when its filter acted and how much it moved F, and its closest approach (to whom and
//! when); for the fleet, the smallest separation over time. `skein sim` and the live
//! report fill it the same way, from the filter's per-step outcome and the fleet's true
//! positions at the trace rate.

use serde::Serialize;

use crate::control::safety::Activity;
use crate::control::Vec3;
use crate::mission::VehicleMode;

/// The fleet at one trace instant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SeparationSample {
    pub t_s: f64,
    /// The smallest distance between two vehicles still flying (∞ with fewer than two).
    pub min_separation_m: f64,
    /// Vehicles whose filter acted since the previous sample.
    pub filtering: usize,
}

/// One vehicle's record in `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VehicleSeparation {
    /// 1-based.
    pub vehicle: usize,
    /// Controller steps, and those in which the filter changed F.
    pub steps: u64,
    pub active_steps: u64,
    /// Mission time with the filter acting, s.
    pub active_s: f64,
    /// The first and last instants it acted, s.
    pub first_active_s: Option<f64>,
    pub last_active_s: Option<f64>,
    /// The largest and the mean ‖F − sat(f)‖ over active steps, N.
    pub max_change_n: f64,
    pub mean_change_n: f64,
    /// Steps with no feasible force (the turn-away fallback).
    pub infeasible_steps: u64,
    /// Its closest approach to another vehicle still flying: the distance, m, the other
    /// vehicle (1-based) and when, s. `None` with no other vehicle.
    pub closest_m: Option<f64>,
    pub closest_to: Option<usize>,
    pub closest_t_s: Option<f64>,
}

/// `metrics.json`'s `separation`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeparationReport {
    /// Whether the filter acted (`[safety] enabled`).
    pub filter_enabled: bool,
    /// D_s, m.
    pub min_separation_m: f64,
    /// The fleet's closest approach, m, between which vehicles, and when.
    pub closest_m: Option<f64>,
    pub closest_pair: Option<[usize; 2]>,
    pub closest_t_s: Option<f64>,
    pub active_steps: u64,
    pub infeasible_steps: u64,
    pub vehicles: Vec<VehicleSeparation>,
}

/// Collects a run's [`SeparationReport`] and its series.
#[derive(Debug, Clone)]
pub struct SeparationRecorder {
    min_separation_m: f64,
    filter_enabled: bool,
    vehicles: Vec<VehicleSeparation>,
    change_sum_n: Vec<f64>,
    filtering_since: Vec<bool>,
    series: Vec<SeparationSample>,
}

impl SeparationRecorder {
    /// For `vehicles`, against D_s = `min_separation_m`, with the filter on or off.
    pub fn new(vehicles: usize, min_separation_m: f64, filter_enabled: bool) -> Self {
        Self {
            min_separation_m,
            filter_enabled,
            vehicles: (1..=vehicles)
                .map(|vehicle| VehicleSeparation {
                    vehicle,
                    steps: 0,
                    active_steps: 0,
                    active_s: 0.0,
                    first_active_s: None,
                    last_active_s: None,
                    max_change_n: 0.0,
                    mean_change_n: 0.0,
                    infeasible_steps: 0,
                    closest_m: None,
                    closest_to: None,
                    closest_t_s: None,
                })
                .collect(),
            change_sum_n: vec![0.0; vehicles],
            filtering_since: vec![false; vehicles],
            series: Vec::new(),
        }
    }

    /// Vehicle `k`'s controller step at `t_s`, which holds for `dt_s`.
    pub fn record_step(&mut self, k: usize, t_s: f64, dt_s: f64, step: &Activity) {
        let Some(v) = self.vehicles.get_mut(k) else {
            return;
        };
        v.steps += 1;
        if !step.active {
            return;
        }
        v.active_steps += 1;
        v.active_s += dt_s;
        v.first_active_s.get_or_insert(t_s);
        v.last_active_s = Some(t_s);
        if step.change_n.is_finite() {
            v.max_change_n = v.max_change_n.max(step.change_n);
            self.change_sum_n[k] += step.change_n;
        }
        v.infeasible_steps += u64::from(step.infeasible);
        self.filtering_since[k] = true;
    }

    /// The fleet's true positions at `t_s`: each vehicle's closest approach, and a sample
    /// of the series. Lost vehicles are out of the sky and left out.
    pub fn record_positions(&mut self, t_s: f64, pos_neu_m: &[Vec3], modes: &[VehicleMode]) {
        let flying = |k: usize| modes.get(k).is_none_or(|m| *m != VehicleMode::Lost);
        let mut fleet_min = f64::INFINITY;
        for i in 0..pos_neu_m.len().min(self.vehicles.len()) {
            if !flying(i) {
                continue;
            }
            for j in i + 1..pos_neu_m.len().min(self.vehicles.len()) {
                if !flying(j) {
                    continue;
                }
                let d = (pos_neu_m[i] - pos_neu_m[j]).norm();
                if !d.is_finite() {
                    continue;
                }
                fleet_min = fleet_min.min(d);
                for (a, b) in [(i, j), (j, i)] {
                    let v = &mut self.vehicles[a];
                    if v.closest_m.is_none_or(|c| d < c) {
                        v.closest_m = Some(d);
                        v.closest_to = Some(b + 1);
                        v.closest_t_s = Some(t_s);
                    }
                }
            }
        }
        let filtering = self.filtering_since.iter().filter(|&&f| f).count();
        self.filtering_since.iter_mut().for_each(|f| *f = false);
        self.series.push(SeparationSample {
            t_s,
            min_separation_m: fleet_min,
            filtering,
        });
    }

    pub fn finish(mut self) -> (SeparationReport, Vec<SeparationSample>) {
        for (v, sum) in self.vehicles.iter_mut().zip(&self.change_sum_n) {
            if v.active_steps > 0 {
                v.mean_change_n = sum / v.active_steps as f64;
            }
        }
        let closest = self
            .vehicles
            .iter()
            .filter_map(|v| Some((v.closest_m?, v.vehicle, v.closest_to?, v.closest_t_s?)))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let report = SeparationReport {
            filter_enabled: self.filter_enabled,
            min_separation_m: self.min_separation_m,
            closest_m: closest.map(|c| c.0),
            closest_pair: closest.map(|c| [c.1.min(c.2), c.1.max(c.2)]),
            closest_t_s: closest.map(|c| c.3),
            active_steps: self.vehicles.iter().map(|v| v.active_steps).sum(),
            infeasible_steps: self.vehicles.iter().map(|v| v.infeasible_steps).sum(),
            vehicles: self.vehicles,
        };
        (report, self.series)
    }
}

/// The spans in which some vehicle's filter acted, as time-axis markers ("filter acts",
/// "filter idle"), so that every figure shows when the filter changed the forces. Spans
/// closer than `merge_s` are one; at most `max_spans` are marked (the rest are in the
/// separation figure).
pub fn activity_markers(series: &[SeparationSample], merge_s: f64, max_spans: usize) -> Vec<(f64, String)> {
    let mut spans: Vec<(f64, f64)> = Vec::new();
    for s in series.iter().filter(|s| s.filtering > 0) {
        match spans.last_mut() {
            Some(last) if s.t_s - last.1 <= merge_s => last.1 = s.t_s,
            _ => spans.push((s.t_s, s.t_s)),
        }
    }
    spans
        .into_iter()
        .take(max_spans)
        .flat_map(|(a, b)| [(a, "filter acts".to_string()), (b, "filter idle".to_string())])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_approaches_name_the_other_vehicle_and_the_time() {
        let mut r = SeparationRecorder::new(3, 10.0, true);
        let flying = [VehicleMode::Flying(skein_protocol::mode::Mode::External); 3];
        r.record_positions(
            0.0,
            &[
                Vec3::zeros(),
                Vec3::new(30.0, 0.0, 0.0),
                Vec3::new(0.0, 100.0, 0.0),
            ],
            &flying,
        );
        r.record_step(
            1,
            0.5,
            0.01,
            &Activity {
                active: true,
                change_n: 4.0,
                infeasible: false,
                considered: 2,
            },
        );
        r.record_step(1, 0.51, 0.01, &Activity::default());
        r.record_positions(
            1.0,
            &[
                Vec3::zeros(),
                Vec3::new(12.0, 0.0, 0.0),
                Vec3::new(0.0, 90.0, 0.0),
            ],
            &flying,
        );
        // Vehicle 3 lost: it no longer counts.
        let mut lost = flying;
        lost[2] = VehicleMode::Lost;
        r.record_positions(
            2.0,
            &[Vec3::zeros(), Vec3::new(40.0, 0.0, 0.0), Vec3::zeros()],
            &lost,
        );
        let (rep, series) = r.finish();
        assert_eq!(rep.closest_m, Some(12.0));
        assert_eq!((rep.closest_pair, rep.closest_t_s), (Some([1, 2]), Some(1.0)));
        assert_eq!(rep.vehicles[2].closest_m, Some(90.0));
        assert_eq!(rep.vehicles[2].closest_to, Some(1));
        let v2 = &rep.vehicles[1];
        assert_eq!((v2.steps, v2.active_steps, v2.max_change_n), (2, 1, 4.0));
        assert_eq!((v2.first_active_s, v2.mean_change_n), (Some(0.5), 4.0));
        assert_eq!(series.iter().map(|s| s.filtering).collect::<Vec<_>>(), [0, 1, 0]);
        assert_eq!(series[2].min_separation_m, 40.0);
    }

    #[test]
    fn activity_spans_are_merged_and_marked() {
        let at = |t_s: f64, filtering: usize| SeparationSample {
            t_s,
            min_separation_m: 20.0,
            filtering,
        };
        let series = [
            at(0.0, 0),
            at(1.0, 1),
            at(1.1, 2),
            at(1.2, 0),
            at(1.3, 1),
            at(5.0, 1),
            at(6.0, 0),
        ];
        let m = activity_markers(&series, 0.5, 8);
        let times: Vec<f64> = m.iter().map(|x| x.0).collect();
        assert_eq!(times, [1.0, 1.3, 5.0, 5.0]);
        assert_eq!(m[0].1, "filter acts");
        assert_eq!(activity_markers(&series, 0.5, 1).len(), 2);
    }
}
