//! Keeps `rmp100.dbc` honest: it parses with the can-dbc crate, describes exactly the RMP frames
//! with the RMP-100 factors, and is the file `rmp_can::dbc` generates. Whether its signals decode
//! like rmp-can is judged by independent implementations, not by a bit walker of this test's
//! own: strict cantools and canmatrix against `rmp decode` on random frames of every id
//! (`tests/tests/fault_campaign/inputs.rs`,
//! `the_dbc_decodes_like_rmp_decode_in_cantools_and_canmatrix`).

use can_dbc::{Dbc, MessageId, ValueType};
use rmp_can::*;

fn dbc() -> &'static Dbc {
    static DBC: std::sync::LazyLock<Dbc> = std::sync::LazyLock::new(|| {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/rmp100.dbc"))
            .expect("read rmp100.dbc");
        Dbc::try_from(text.as_str()).expect("rmp100.dbc parses")
    });
    &DBC
}

const RMP_IDS: [u16; 12] = [
    0x400, 0x401, 0x402, 0x403, 0x404, 0x405, 0x406, 0x407, 0x412, 0x413, 0x680, 0x688,
];

#[test]
fn the_dbc_describes_exactly_the_rmp_frames() {
    let dbc = dbc();
    let mut ids: Vec<u16> = dbc
        .messages
        .iter()
        .map(|m| match m.id {
            MessageId::Standard(id) => id,
            MessageId::Extended(id) => panic!("extended id {id:#x} in rmp100.dbc"),
        })
        .collect();
    ids.sort_unstable();
    assert_eq!(ids, RMP_IDS);
    for m in &dbc.messages {
        assert_eq!(m.size, 8, "{}", m.name);
    }
    // Both integrator words and the SI signals carry the RMP-100 factors.
    let sig = |id, name| dbc.signal_by_name(MessageId::Standard(id), name).unwrap();
    assert_eq!(sig(0x402, "LeftWheelVelocity").factor, 1.0 / 401.0);
    assert!(sig(0x402, "YawRate").factor < 0.0);
    assert!(sig(0x413, "TurnCommand").factor < 0.0);
    assert_eq!(
        sig(0x403, "LeftWheelDisplacementHigh").value_type,
        ValueType::Signed
    );
}

#[test]
fn the_committed_dbc_is_the_generated_one() {
    let mut want = String::new();
    rmp_can::dbc::write_dbc(&mut want, &Platform::rmp100()).unwrap();
    let have = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/rmp100.dbc"))
        .expect("read rmp100.dbc");
    assert!(
        have == want,
        "rmp100.dbc differs from rmp_can::dbc: regenerate it with \
         `cargo run -p rmp-can --example write_dbc > crates/rmp-can/rmp100.dbc`"
    );
}
