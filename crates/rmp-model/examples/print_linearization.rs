//! Prints the RMP-100 linearisation about upright rest and the chapter 7 coefficients.
//!
//! `cargo run -p rmp-model --example print_linearization`

use rmp_model::{Dynamics, InputMap, Parameters, ThesisCoefficients};

fn main() {
    let p = Parameters::rmp100();
    for map in [InputMap::BodyReaction, InputMap::ThesisPrinted] {
        let model = Dynamics::rmp100().with_input_map(map);
        let lin = model.linearize_upright();
        println!("{map:?}: A = {:.6} B = {:.6}", lin.a, lin.b);
        println!("  from A, B:  {:?}", lin.coefficients());
        println!("  derived:    {:?}", ThesisCoefficients::derived(&p, map));
        println!("  eigenvalues: {:?}", lin.eigenvalues());
    }
    println!("printed (chapter 7): {:?}", ThesisCoefficients::printed(&p));
}
