//! The push-recovery bound of tractor mode ([`rmp_control::tractor::push_bound`]) over the
//! robots of `examples/sweeps/push-recovery.toml`: body mass 80..120 % × centre-of-mass
//! distance 85..115 % of the RMP-100's, each with its own firmware limits. A sweep's
//! `max_recovered_without_support_contact_n_s` per robot is judged against this table.
//!
//! `cargo run --release -p rmp-control --example push_bound [-- --json]`

use rmp_control::tractor::push_bound::{PushLimits, push_bound_n_s};
use rmp_model::Parameters;

const MASS_SCALES: [f64; 5] = [0.8, 0.9, 1.0, 1.1, 1.2];
const COM_SCALES: [f64; 3] = [0.85, 1.0, 1.15];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let json = std::env::args().any(|a| a == "--json");
    let nominal = Parameters::rmp100();
    let mut rows = Vec::new();
    for m in MASS_SCALES {
        for c in COM_SCALES {
            let mut p = nominal;
            p.pendulum.mass_kg *= m;
            p.pendulum.com_distance_m *= c;
            let bound = push_bound_n_s(&p, &PushLimits::for_robot(&p))?;
            rows.push((m, c, p.pendulum.mass_kg, p.pendulum.com_distance_m, bound));
        }
    }
    if json {
        let v: Vec<_> = rows
            .iter()
            .map(|&(m, c, kg, l, b)| {
                serde_json::json!({
                    "mass_scale": m, "com_scale": c, "mass_kg": kg,
                    "com_distance_m": l, "push_bound_n_s": b
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("mass  COM   body kg  COM m   bound N·s");
        for (m, c, kg, l, b) in rows {
            println!("{m:4.2}  {c:4.2}  {kg:7.3}  {l:6.4}  {b:6.2}");
        }
    }
    Ok(())
}
