//! The selection grammar SEL (`tag:0-2`, `index:0-3,7`, `element:C,H`, …):
//! `atoms::Selection::parse`, used by every key and flag that takes atoms.
//! A selection it accepts prints as text that parses back to it, and
//! resolves against a small structure to ascending, distinct, in-range
//! indices or to an error.
#![no_main]

use libfuzzer_sys::fuzz_target;

use curvhop_atoms::Selection;

fuzz_target!(|data: &[u8]| {
    let Some(text) = curvhop_fuzz::text(data) else {
        return;
    };
    let Ok(selection) = Selection::parse(text) else {
        return;
    };
    let printed = selection.to_string();
    match Selection::parse(&printed) {
        Ok(again) => assert_eq!(again, selection, "`{text}` printed as `{printed}`"),
        Err(error) => panic!("`{text}` printed as `{printed}`, which does not parse: {error}"),
    }
    let reference = curvhop_fuzz::reference();
    if let Ok(indices) = selection.indices(&reference) {
        assert!(indices.windows(2).all(|w| w[0] < w[1]), "{indices:?}");
        assert!(indices.iter().all(|&i| i < reference.len()), "{indices:?}");
    }
});
