//! Writes `rmp100.dbc` to stdout from rmp-can's frame description (`rmp_can::dbc`):
//! `cargo run -p rmp-can --example write_dbc > crates/rmp-can/rmp100.dbc`.

fn main() {
    let mut text = String::new();
    rmp_can::dbc::write_dbc(&mut text, &rmp_can::Platform::rmp100()).expect("write to a String");
    print!("{text}");
}
