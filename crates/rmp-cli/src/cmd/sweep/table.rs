//! The sweep's table: one CSV row per case (`cases.csv`), and the pitch envelopes per
//! controller (`envelope.csv`). Numbers are written in Rust's shortest round-trip form, so a
//! table read back holds the very values that were written: `rmp sweep merge` rebuilds the
//! report from the shards' tables and gets what the whole run computed.

use std::collections::BTreeMap;

use super::metrics::{CaseMetrics, ENVELOPE_BIN_S, Envelope, Outcome};

/// One case's row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Case index.
    pub case: u64,
    /// Scenario index.
    pub scenario: u64,
    /// Controller.
    pub controller: String,
    /// The simulator's seed.
    pub seed: u64,
    /// One value per axis.
    pub values: Vec<f64>,
    /// The measurements.
    pub metrics: CaseMetrics,
    /// The `rmp run` command line of the case.
    pub command: String,
}

const METRIC_COLUMNS: [&str; 12] = [
    "outcome",
    "cause",
    "safe_stop_s",
    "support_contact_s",
    "max_abs_pitch_rad",
    "tracking_rms_m",
    "tracking_max_m",
    "tracking_max_second_half_m",
    "settling_s",
    "peak_torque_nm",
    "peak_wheel_speed_m_s",
    "energy_j",
];

/// The header of a table with `axes`.
pub fn header(axes: &[&str]) -> Vec<String> {
    let mut h: Vec<String> = ["case", "scenario", "controller", "seed"]
        .map(String::from)
        .into();
    h.extend(axes.iter().map(|a| a.to_string()));
    h.extend(METRIC_COLUMNS.map(String::from));
    h.push("command".into());
    h
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// One CSV field, quoted when it must be (RFC 4180).
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The rows as CSV text.
pub fn to_csv(axes: &[&str], rows: &[Row]) -> String {
    let mut o = header(axes).join(",");
    o.push('\n');
    for r in rows {
        let m = &r.metrics;
        let mut f: Vec<String> = vec![
            r.case.to_string(),
            r.scenario.to_string(),
            field(&r.controller),
            r.seed.to_string(),
        ];
        f.extend(r.values.iter().map(f64::to_string));
        f.extend([
            m.outcome.as_str().to_string(),
            field(&m.cause),
            opt(m.safe_stop_s),
            opt(m.support_contact_s),
            m.max_abs_pitch_rad.to_string(),
            opt(m.tracking_rms_m),
            opt(m.tracking_max_m),
            opt(m.tracking_max_second_half_m),
            opt(m.settling_s),
            m.peak_torque_nm.to_string(),
            m.peak_wheel_speed_m_s.to_string(),
            m.energy_j.to_string(),
            field(&r.command),
        ]);
        o.push_str(&f.join(","));
        o.push('\n');
    }
    o
}

/// Splits CSV text into records of fields (RFC 4180 quoting).
pub fn parse_csv(text: &str) -> Result<Vec<Vec<String>>, String> {
    let mut out = Vec::new();
    let mut rec = Vec::new();
    let mut cur = String::new();
    let mut chars = text.chars().peekable();
    let mut quoted = false;
    let mut line = 1;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                cur.push('"');
            }
            (true, '"') => quoted = false,
            (true, c) => {
                if c == '\n' {
                    line += 1;
                }
                cur.push(c)
            }
            (false, '"') if cur.is_empty() => quoted = true,
            (false, ',') => rec.push(std::mem::take(&mut cur)),
            (false, '\n') => {
                rec.push(std::mem::take(&mut cur));
                out.push(std::mem::take(&mut rec));
                line += 1;
            }
            (false, '\r') => {}
            (false, c) => cur.push(c),
        }
    }
    if quoted {
        return Err(format!("line {line}: unterminated quoted field"));
    }
    if !cur.is_empty() || !rec.is_empty() {
        rec.push(cur);
        out.push(rec);
    }
    Ok(out)
}

/// Reads a table written by [`to_csv`] for `axes`.
pub fn from_csv(text: &str, axes: &[&str]) -> Result<Vec<Row>, String> {
    let recs = parse_csv(text)?;
    let want = header(axes);
    let Some((head, body)) = recs.split_first() else {
        return Err("empty table".into());
    };
    if *head != want {
        return Err(format!(
            "the header is not this spec's: {} (expected {})",
            head.join(","),
            want.join(",")
        ));
    }
    body.iter()
        .enumerate()
        .map(|(i, r)| parse_row(r, axes.len()).map_err(|e| format!("row {}: {e}", i + 2)))
        .collect()
}

fn parse_row(r: &[String], n_axes: usize) -> Result<Row, String> {
    if r.len() != 4 + n_axes + METRIC_COLUMNS.len() + 1 {
        return Err(format!("{} fields", r.len()));
    }
    let num = |i: usize| -> Result<f64, String> {
        r[i].parse::<f64>()
            .map_err(|_| format!("'{}' is not a number", r[i]))
    };
    let onum = |i: usize| -> Result<Option<f64>, String> {
        if r[i].is_empty() {
            Ok(None)
        } else {
            num(i).map(Some)
        }
    };
    let int = |i: usize| -> Result<u64, String> {
        r[i].parse::<u64>()
            .map_err(|_| format!("'{}' is not a count", r[i]))
    };
    let m0 = 4 + n_axes;
    Ok(Row {
        case: int(0)?,
        scenario: int(1)?,
        controller: r[2].clone(),
        seed: int(3)?,
        values: (4..m0).map(num).collect::<Result<_, _>>()?,
        metrics: CaseMetrics {
            outcome: Outcome::parse(&r[m0]).ok_or_else(|| format!("outcome '{}'", r[m0]))?,
            cause: r[m0 + 1].clone(),
            safe_stop_s: onum(m0 + 2)?,
            support_contact_s: onum(m0 + 3)?,
            max_abs_pitch_rad: num(m0 + 4)?,
            tracking_rms_m: onum(m0 + 5)?,
            tracking_max_m: onum(m0 + 6)?,
            tracking_max_second_half_m: onum(m0 + 7)?,
            settling_s: onum(m0 + 8)?,
            peak_torque_nm: num(m0 + 9)?,
            peak_wheel_speed_m_s: num(m0 + 10)?,
            energy_j: num(m0 + 11)?,
        },
        command: r[m0 + 12].clone(),
    })
}

/// The envelopes as CSV: `controller,t_s,min_pitch_rad,max_pitch_rad` per bin.
pub fn envelopes_to_csv(envelopes: &BTreeMap<String, Envelope>) -> String {
    let mut o = String::from("controller,t_s,min_pitch_rad,max_pitch_rad\n");
    for (c, e) in envelopes {
        for (i, (lo, hi)) in e.min.iter().zip(&e.max).enumerate() {
            o.push_str(&format!(
                "{},{},{lo},{hi}\n",
                field(c),
                i as f64 * ENVELOPE_BIN_S
            ));
        }
    }
    o
}

/// Reads [`envelopes_to_csv`]'s text.
pub fn envelopes_from_csv(text: &str) -> Result<BTreeMap<String, Envelope>, String> {
    let recs = parse_csv(text)?;
    let mut out: BTreeMap<String, Envelope> = BTreeMap::new();
    for (i, r) in recs.iter().enumerate().skip(1) {
        let [c, _t, lo, hi] = r.as_slice() else {
            return Err(format!("envelope row {}: {} fields", i + 1, r.len()));
        };
        let p = |s: &str| {
            s.parse::<f64>()
                .map_err(|_| format!("envelope row {}: '{s}' is not a number", i + 1))
        };
        let e = out.entry(c.clone()).or_insert(Envelope {
            min: Vec::new(),
            max: Vec::new(),
        });
        e.min.push(p(lo)?);
        e.max.push(p(hi)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> Row {
        Row {
            case: 3,
            scenario: 1,
            controller: "lqr-regulator".into(),
            seed: u64::MAX,
            values: vec![0.1 + 0.2, 57.0],
            metrics: CaseMetrics {
                outcome: Outcome::Fell,
                cause: "pitch 0.300 rad, beyond \"x\"".into(),
                safe_stop_s: Some(2.3),
                support_contact_s: Some(2.31),
                max_abs_pitch_rad: 0.26,
                tracking_rms_m: None,
                tracking_max_m: None,
                tracking_max_second_half_m: None,
                settling_s: None,
                peak_torque_nm: 1.0 / 3.0,
                peak_wheel_speed_m_s: 2.0,
                energy_j: 1e-300,
            },
            command: "rmp run --x0 0,0,0,0.05 --fault 'a b'".into(),
        }
    }

    #[test]
    fn a_table_reads_back_exactly() {
        let rows = vec![row(), row()];
        let text = to_csv(&["j", "sim.robot.pendulum.mass_kg"], &rows);
        let back = from_csv(&text, &["j", "sim.robot.pendulum.mass_kg"]).unwrap();
        assert_eq!(back, rows);
        assert!(from_csv(&text, &["j"]).unwrap_err().contains("header"));
    }

    #[test]
    fn envelopes_read_back_exactly() {
        let mut e = Envelope::new(0.1);
        e.min[0] = -0.1;
        e.max[0] = 1.0 / 7.0;
        let m = BTreeMap::from([("a".to_string(), e)]);
        let back = envelopes_from_csv(&envelopes_to_csv(&m)).unwrap();
        assert_eq!(back["a"].max[0], 1.0 / 7.0);
        assert!(back["a"].min[1].is_nan());
    }
}
