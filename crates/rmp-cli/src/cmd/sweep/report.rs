//! The sweep's report, computed from the table alone (so a merge of shards computes the
//! same): per controller the success rate with its Wilson 95 % interval, percentiles of
//! every metric, the worst cases and every failed case's `rmp run` command line; the heat map
//! cells over two grid axes; and, for a sweep over an impulse's size, the push-recovery
//! summary.

use std::collections::BTreeMap;

use serde::Serialize;

use super::metrics::Outcome;
use super::spec::Spec;
use super::table::Row;

/// z of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// How many worst cases the report lists per controller.
pub const WORST: usize = 5;

/// The Wilson score interval of `k` successes in `n` trials at 95 %: unlike the normal
/// approximation it stays within [0, 1] and is honest at 0 or n successes.
pub fn wilson95(k: u64, n: u64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Percentiles of one metric (nearest rank; NaN and missing values left out).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Percentiles {
    /// Values counted.
    pub n: usize,
    /// Median.
    pub p50: Option<f64>,
    /// 90th percentile.
    pub p90: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// Maximum.
    pub max: Option<f64>,
}

impl Percentiles {
    /// Of `values`.
    pub fn of(values: impl Iterator<Item = Option<f64>>) -> Self {
        let mut v: Vec<f64> = values.flatten().filter(|x| !x.is_nan()).collect();
        v.sort_by(f64::total_cmp);
        let at = |p: f64| {
            (!v.is_empty()).then(|| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1])
        };
        Self {
            n: v.len(),
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            max: at(1.0),
        }
    }
}

/// A case named in the report.
#[derive(Debug, Clone, Serialize)]
pub struct CaseRef {
    /// Index.
    pub case: u64,
    /// How it ended.
    pub outcome: &'static str,
    /// Why.
    pub cause: String,
    /// Max |pitch|, rad.
    pub max_abs_pitch_rad: f64,
    /// The axes' values.
    pub values: BTreeMap<String, f64>,
    /// The `rmp run` command line that runs it alone.
    pub command: String,
}

/// One controller's part.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerReport {
    /// Cases.
    pub cases: u64,
    /// Stood to the end.
    pub stood: u64,
    /// Fell.
    pub fell: u64,
    /// Safe-stopped without a fall.
    pub safe_stop: u64,
    /// Never armed.
    pub startup_failed: u64,
    /// stood / cases.
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub success_ci95: [f64; 2],
    /// Percentiles per metric.
    pub metrics: BTreeMap<&'static str, Percentiles>,
    /// The cases of largest |pitch| (failed ones first).
    pub worst: Vec<CaseRef>,
    /// Every case that did not stand.
    pub failed: Vec<CaseRef>,
}

/// The push-recovery summary of one controller.
#[derive(Debug, Clone, Serialize)]
pub struct PushRecovery {
    /// The largest impulse J of the sweep such that every case of this controller with an
    /// impulse ≤ J stood (null: it failed at the smallest), N·s.
    pub max_recovered_impulse_n_s: Option<f64>,
    /// The smallest impulse at which a case failed (null: none failed), N·s.
    pub first_failed_impulse_n_s: Option<f64>,
    /// As `max_recovered_impulse_n_s`, counting a case whose body touched its support (and
    /// came back) as failed too, N·s.
    pub max_recovered_without_support_contact_n_s: Option<f64>,
    /// Per impulse value: [impulse, cases, stood].
    pub by_impulse: Vec<[f64; 3]>,
}

/// A heat map's cells: success over two grid axes, every other axis pooled.
#[derive(Debug, Clone, Serialize)]
pub struct Heatmap {
    /// Axis of the columns.
    pub x_axis: String,
    /// Axis of the rows.
    pub y_axis: String,
    /// Its values.
    pub x: Vec<f64>,
    /// Its values.
    pub y: Vec<f64>,
    /// `[y][x]`: cases, stood.
    pub cells: Vec<Vec<[u64; 2]>>,
}

/// The whole report (`report.json`, `rmp sweep --json`).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The spec's seed.
    pub seed: u64,
    /// Cases in the report.
    pub cases: u64,
    /// Robot time of each case, s.
    pub duration_s: f64,
    /// The axes, in the table's order.
    pub axes: Vec<String>,
    /// Per controller, in the spec's order of names (sorted keys).
    pub controllers: BTreeMap<String, ControllerReport>,
    /// Heat maps per controller (a sweep with two grid axes).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub heatmaps: BTreeMap<String, Heatmap>,
    /// Push recovery per controller (a sweep over an `impulse` fault's size).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub push_recovery: BTreeMap<String, PushRecovery>,
}

fn case_ref(r: &Row, axes: &[String]) -> CaseRef {
    CaseRef {
        case: r.case,
        outcome: r.metrics.outcome.as_str(),
        cause: r.metrics.cause.clone(),
        max_abs_pitch_rad: r.metrics.max_abs_pitch_rad,
        values: axes.iter().cloned().zip(r.values.iter().copied()).collect(),
        command: r.command.clone(),
    }
}

fn controller_report(rows: &[&Row], axes: &[String]) -> ControllerReport {
    let count = |o: Outcome| rows.iter().filter(|r| r.metrics.outcome == o).count() as u64;
    let n = rows.len() as u64;
    let stood = count(Outcome::Stood);
    type Get = fn(&Row) -> Option<f64>;
    let columns: [(&'static str, Get); 8] = [
        ("max_abs_pitch_rad", |r| Some(r.metrics.max_abs_pitch_rad)),
        ("settling_s", |r| r.metrics.settling_s),
        ("peak_torque_nm", |r| Some(r.metrics.peak_torque_nm)),
        ("peak_wheel_speed_m_s", |r| {
            Some(r.metrics.peak_wheel_speed_m_s)
        }),
        ("energy_j", |r| Some(r.metrics.energy_j)),
        ("tracking_rms_m", |r| r.metrics.tracking_rms_m),
        ("tracking_max_m", |r| r.metrics.tracking_max_m),
        ("tracking_max_second_half_m", |r| {
            r.metrics.tracking_max_second_half_m
        }),
    ];
    let metrics = columns
        .iter()
        .map(|(k, f)| (*k, Percentiles::of(rows.iter().map(|r| f(r)))))
        .collect();
    let mut by_badness: Vec<&&Row> = rows.iter().collect();
    by_badness.sort_by(|a, b| {
        let fa = a.metrics.outcome != Outcome::Stood;
        let fb = b.metrics.outcome != Outcome::Stood;
        fb.cmp(&fa)
            .then(
                b.metrics
                    .max_abs_pitch_rad
                    .total_cmp(&a.metrics.max_abs_pitch_rad),
            )
            .then(a.case.cmp(&b.case))
    });
    ControllerReport {
        cases: n,
        stood,
        fell: count(Outcome::Fell),
        safe_stop: count(Outcome::SafeStop),
        startup_failed: count(Outcome::StartupFailed),
        success_rate: if n > 0 { stood as f64 / n as f64 } else { 0.0 },
        success_ci95: wilson95(stood, n),
        metrics,
        worst: by_badness
            .iter()
            .take(WORST)
            .map(|r| case_ref(r, axes))
            .collect(),
        failed: rows
            .iter()
            .filter(|r| r.metrics.outcome != Outcome::Stood)
            .map(|r| case_ref(r, axes))
            .collect(),
    }
}

fn distinct(v: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = v.collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| a.to_bits() == b.to_bits());
    v
}

fn heatmap(rows: &[&Row], ix: usize, iy: usize, axes: &[String]) -> Heatmap {
    let x = distinct(rows.iter().map(|r| r.values[ix]));
    let y = distinct(rows.iter().map(|r| r.values[iy]));
    let mut cells = vec![vec![[0u64; 2]; x.len()]; y.len()];
    let pos = |v: &[f64], a: f64| v.iter().position(|b| b.to_bits() == a.to_bits());
    for r in rows {
        if let (Some(i), Some(j)) = (pos(&x, r.values[ix]), pos(&y, r.values[iy])) {
            cells[j][i][0] += 1;
            cells[j][i][1] += u64::from(r.metrics.outcome == Outcome::Stood);
        }
    }
    Heatmap {
        x_axis: axes[ix].clone(),
        y_axis: axes[iy].clone(),
        x,
        y,
        cells,
    }
}

fn push_recovery(rows: &[&Row], ij: usize) -> PushRecovery {
    let js = distinct(rows.iter().map(|r| r.values[ij]));
    let by_impulse: Vec<[f64; 3]> = js
        .iter()
        .map(|j| {
            let at: Vec<_> = rows
                .iter()
                .filter(|r| r.values[ij].to_bits() == j.to_bits())
                .collect();
            let stood = at
                .iter()
                .filter(|r| r.metrics.outcome == Outcome::Stood)
                .count();
            [*j, at.len() as f64, stood as f64]
        })
        .collect();
    let first_failed = by_impulse.iter().find(|b| b[2] < b[1]).map(|b| b[0]);
    let max_recovered = by_impulse
        .iter()
        .take_while(|b| b[2] == b[1])
        .last()
        .map(|b| b[0]);
    let clean =
        |r: &&&Row| r.metrics.outcome == Outcome::Stood && r.metrics.support_contact_s.is_none();
    let max_clean = js
        .iter()
        .take_while(|j| {
            rows.iter()
                .filter(|r| r.values[ij].to_bits() == j.to_bits())
                .all(|r| clean(&r))
        })
        .last()
        .copied();
    PushRecovery {
        max_recovered_without_support_contact_n_s: max_clean,
        max_recovered_impulse_n_s: max_recovered,
        first_failed_impulse_n_s: first_failed,
        by_impulse,
    }
}

impl Report {
    /// The report of `rows` (in case order) of a sweep of `spec`.
    pub fn build(spec: &Spec, rows: &[Row]) -> Report {
        let axes: Vec<String> = spec.axis_names().iter().map(|s| s.to_string()).collect();
        let mut per: BTreeMap<String, Vec<&Row>> = BTreeMap::new();
        for c in &spec.controllers {
            per.entry(c.clone()).or_default();
        }
        for r in rows {
            per.entry(r.controller.clone()).or_default().push(r);
        }
        let controllers = per
            .iter()
            .map(|(c, rs)| (c.clone(), controller_report(rs, &axes)))
            .collect();
        let mut heatmaps = BTreeMap::new();
        if let Some([a, b]) = spec.heatmap_axes() {
            let ix = axes.iter().position(|x| *x == a);
            let iy = axes.iter().position(|x| *x == b);
            if let (Some(ix), Some(iy)) = (ix, iy) {
                for (c, rs) in &per {
                    heatmaps.insert(c.clone(), heatmap(rs, ix, iy, &axes));
                }
            }
        }
        let mut push = BTreeMap::new();
        if let Some(ij) = spec.impulse_axis() {
            for (c, rs) in &per {
                push.insert(c.clone(), push_recovery(rs, ij));
            }
        }
        Report {
            seed: spec.seed,
            cases: rows.len() as u64,
            duration_s: spec.duration_s,
            axes,
            controllers,
            heatmaps,
            push_recovery: push,
        }
    }

    /// The JSON text (pretty, newline-terminated).
    pub fn json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// The human summary.
    pub fn text(&self) -> String {
        let mut o = format!(
            "rmp sweep: {} cases of {} s (seed {})\n",
            self.cases, self.duration_s, self.seed
        );
        let f = |p: Option<f64>, k: f64| p.map_or("-".to_string(), |v| format!("{:.2}", v * k));
        for (c, r) in &self.controllers {
            o.push_str(&format!(
                "  {c}: {}/{} stood ({:.1} %, 95 % CI {:.1}-{:.1} %); {} fell, {} safe stops\n",
                r.stood,
                r.cases,
                r.success_rate * 100.0,
                r.success_ci95[0] * 100.0,
                r.success_ci95[1] * 100.0,
                r.fell,
                r.safe_stop
            ));
            if let Some(p) = r.metrics.get("max_abs_pitch_rad") {
                let d = 180.0 / std::f64::consts::PI;
                o.push_str(&format!(
                    "    max |pitch| p50 {}° p90 {}° p99 {}° max {}°\n",
                    f(p.p50, d),
                    f(p.p90, d),
                    f(p.p99, d),
                    f(p.max, d)
                ));
            }
            if let Some(p) = r.metrics.get("peak_torque_nm") {
                o.push_str(&format!(
                    "    peak wheel torque p50 {} N·m p99 {} N·m; settling p50 {} s p99 {} s\n",
                    f(p.p50, 1.0),
                    f(p.p99, 1.0),
                    f(r.metrics["settling_s"].p50, 1.0),
                    f(r.metrics["settling_s"].p99, 1.0)
                ));
            }
            if let Some(pr) = self.push_recovery.get(c) {
                let line = match (pr.max_recovered_impulse_n_s, pr.first_failed_impulse_n_s) {
                    (Some(j), Some(f)) => {
                        format!("held every push up to {j} N·s; the first failure at {f} N·s")
                    }
                    (Some(j), None) => format!("held every push (up to {j} N·s)"),
                    (None, Some(f)) => format!("failed at the smallest push, {f} N·s"),
                    (None, None) => "no cases".to_string(),
                };
                o.push_str(&format!("    push recovery: {line}\n"));
            }
            for w in r.failed.iter().take(3) {
                o.push_str(&format!(
                    "    failed case {} ({}: {}): {}\n",
                    w.case, w.outcome, w.cause, w.command
                ));
            }
            if r.failed.len() > 3 {
                o.push_str(&format!(
                    "    … {} more failed cases in report.json\n",
                    r.failed.len() - 3
                ));
            }
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_the_textbook() {
        // Brown, Cai & DasGupta (2001): 0/10 -> [0, 0.2775], 5/10 -> [0.2366, 0.7634]
        let [lo, hi] = wilson95(0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.2775).abs() < 1e-4, "{hi}");
        let [lo, hi] = wilson95(5, 10);
        assert!((lo - 0.2366).abs() < 1e-4 && (hi - 0.7634).abs() < 1e-4);
        assert!((wilson95(10, 10)[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let p = Percentiles::of(
            (1..=100)
                .map(|i| Some(i as f64))
                .chain([None, Some(f64::NAN)]),
        );
        assert_eq!(
            (p.n, p.p50, p.p90, p.p99, p.max),
            (100, Some(50.0), Some(90.0), Some(99.0), Some(100.0))
        );
        assert_eq!(Percentiles::of(std::iter::empty()).p50, None);
    }
}
