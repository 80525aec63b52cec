//! Prints the default simulator configuration as TOML (the source of `rmp100-sim.toml`).
//!
//! `cargo run -p rmp-sim --example print_default_config > crates/rmp-sim/examples/rmp100-sim.toml`

fn main() {
    match rmp_sim::SimConfig::default().to_toml_string() {
        Ok(text) => print!("{text}"),
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    }
}
