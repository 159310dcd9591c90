//! GFN0-xTB through libxtb against the xtb program, in a test process of its
//! own: once GFN0-xTB has been set up, libxtb 6.5 cannot set up GFN2-xTB
//! correctly any more, and curvhop refuses to (tested here too).
//!
//! Skips with a message where libxtb or the program is missing, unless
//! `CURVHOP_REQUIRE_XTB=1`.

mod xtb_support;

use curvhop_potentials::xtb::{Method, Xtb, XtbOptions};
use curvhop_potentials::{Potential, PotentialError};
use xtb_support::{
    check_forces, compare_with_program, periodic_water, read_molecule, water, xtb_available,
};

#[test]
fn gfn0_equals_the_program_and_then_gfn2_is_refused() {
    if !xtb_available() {
        return;
    }
    for name in ["methane", "benzene", "retinoic_acid"] {
        compare_with_program(name, &read_molecule(name), Method::Gfn0);
    }
    compare_with_program("periodic water", &periodic_water(), Method::Gfn0);

    let gfn0 = Xtb::new(XtbOptions {
        accuracy: Some(0.01),
        ..XtbOptions::new(Method::Gfn0)
    })
    .expect("libxtb loads");
    check_forces(&gfn0, &water(), 1e-4, 1e-4);
    check_forces(&gfn0, &periodic_water(), 1e-4, 1e-4);

    // One test, so that the order is fixed: GFN0 has been set up above.
    let error = Xtb::with_method(Method::Gfn2)
        .expect("libxtb loads")
        .energy(&water())
        .expect_err("GFN2 after GFN0");
    match error {
        PotentialError::Engine { message, .. } => {
            assert!(message.contains("separate processes"), "{message}");
        }
        other => panic!("expected an engine error, got {other:?}"),
    }
}
