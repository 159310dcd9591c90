//! The constraint grammar WHAT (`stretches`, `bend:0-1-2`, `atoms:SEL`, …):
//! `constraints::Constraint::parse`, used by `--constrain` and
//! `[moves] constrain`. A constraint it accepts prints as text that parses
//! back to it.
#![no_main]

use libfuzzer_sys::fuzz_target;

use curvhop_constraints::Constraint;

fuzz_target!(|data: &[u8]| {
    let Some(text) = curvhop_fuzz::text(data) else {
        return;
    };
    let Ok(constraint) = Constraint::parse(text) else {
        return;
    };
    let printed = constraint.to_string();
    match Constraint::parse(&printed) {
        Ok(again) => assert_eq!(again, constraint, "`{text}` printed as `{printed}`"),
        Err(error) => panic!("`{text}` printed as `{printed}`, which does not parse: {error}"),
    }
});
