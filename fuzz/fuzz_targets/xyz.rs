//! Extended and plain XYZ: `atoms::io::parse`, the reader behind every
//! structure file the program takes. Whatever it reads, the writer either
//! refuses or writes text that reads back to the same text; the cell of a
//! frame that has one gives a lattice or an error; a small frame gives its
//! neighbour pairs or an error.
#![no_main]

use libfuzzer_sys::fuzz_target;

use curvhop_atoms::io::{parse, to_extxyz_string};
use curvhop_atoms::neighbours::neighbour_pairs;

fuzz_target!(|data: &[u8]| {
    let Some(text) = curvhop_fuzz::text(data) else {
        return;
    };
    let Ok(frames) = parse(text, "fuzz.xyz") else {
        return;
    };
    for frame in &frames {
        let _ = frame.validate();
        let _ = frame.lattice();
        let mut wrapped = frame.clone();
        let _ = wrapped.wrap();
        // The pair search is what `coords` and every model start with; a
        // small frame keeps each input fast (the size limit is the
        // hostile-structure tests' business).
        if frame.len() <= 64 {
            let _ = neighbour_pairs(frame, 3.0);
        }
    }
    if let Ok(written) = to_extxyz_string(&frames) {
        let again = match parse(&written, "written.xyz") {
            Ok(again) => again,
            Err(error) => panic!("the writer wrote what the reader refuses: {error}\n{written}"),
        };
        match to_extxyz_string(&again) {
            Ok(rewritten) => {
                assert_eq!(written, rewritten, "write → read → write changed the text")
            }
            Err(error) => panic!("a structure read from written text cannot be written: {error}"),
        }
    }
});
