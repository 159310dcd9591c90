//! Bad extended XYZ: each error names the file and the line, and says what was expected.

use curvhop_atoms::io::{ReadError, parse, read_file, read_first};

/// Parse `text` as `bad.xyz`, expect an error at `line` whose message contains `needle`.
fn expect_error(text: &str, line: usize, needle: &str) {
    match parse(text, "bad.xyz") {
        Ok(frames) => panic!(
            "expected an error, read {} frames from:\n{text}",
            frames.len()
        ),
        Err(error) => {
            let shown = error.to_string();
            assert!(
                shown.starts_with(&format!("bad.xyz:{line}: ")),
                "error `{shown}` should point at bad.xyz:{line}"
            );
            assert!(
                shown.contains(needle),
                "error `{shown}` should mention `{needle}`"
            );
            assert_eq!(error.line(), Some(line));
            assert_eq!(error.file(), "bad.xyz");
        }
    }
}

const GOOD_HEADER: &str = "Properties=species:S:1:pos:R:3 pbc=\"F F F\"";

#[test]
fn truncated_file() {
    let text = format!("3\n{GOOD_HEADER}\nH 0 0 0\nH 0 0 1\n");
    expect_error(
        &text,
        1,
        "declares 3 atoms but the file ends after 2 atom lines",
    );
    expect_error("2\n", 1, "ends before its comment line");
}

#[test]
fn truncated_second_frame() {
    let text = format!("1\n{GOOD_HEADER}\nH 0 0 0\n2\n{GOOD_HEADER}\nH 0 0 0\n");
    expect_error(&text, 4, "declares 2 atoms");
}

#[test]
fn non_integer_or_wrong_atom_count() {
    expect_error(
        &format!("two\n{GOOD_HEADER}\nH 0 0 0\nH 0 0 1\n"),
        1,
        "expected the number of atoms",
    );
    expect_error(
        &format!("-2\n{GOOD_HEADER}\nH 0 0 0\nH 0 0 1\n"),
        1,
        "found `-2`",
    );
    expect_error(
        &format!("2.5\n{GOOD_HEADER}\nH 0 0 0\nH 0 0 1\n"),
        1,
        "non-negative integer",
    );
    // A count too small leaves an atom line where the next count should be.
    expect_error(
        &format!("1\n{GOOD_HEADER}\nH 0 0 0\nH 0 0 1\n"),
        4,
        "is the atom count of the frame at line 1 too small?",
    );
}

#[test]
fn unknown_element() {
    expect_error(
        &format!("2\n{GOOD_HEADER}\nH 0 0 0\nQq 0 0 1\n"),
        4,
        "expected a chemical symbol",
    );
    expect_error("1\n\nXx 0 0 0\n", 3, "`Xx`");
    expect_error("1\n\n0 0 0 0\n", 3, "chemical symbol");
    expect_error("1\n\n97 0 0 0\n", 3, "chemical symbol");
    let z = "1\nProperties=Z:I:1:pos:R:3\n200 0 0 0\n";
    expect_error(z, 3, "atomic number 200");
}

#[test]
fn non_numeric_coordinate() {
    expect_error(
        &format!("2\n{GOOD_HEADER}\nH 0 0 0\nH 0 zero 1\n"),
        4,
        "column 3 (`pos`) of atom 2: expected a real number, found `zero`",
    );
    expect_error("1\n\nC 0 0 nan\n", 3, "finite coordinate");
    expect_error("1\n\nC 0 0\n", 3, "expects 4");
}

#[test]
fn properties_that_do_not_match_the_columns() {
    let spec = "Properties=species:S:1:pos:R:3:forces:R:3";
    expect_error(
        &format!("1\n{spec}\nH 0 0 0 1 2\n"),
        3,
        "atom 1 has 6 columns but Properties expects 7",
    );
    expect_error(&format!("1\n{spec}\nH 0 0 0 1 2 3 4\n"), 3, "has 8 columns");
    expect_error("1\nProperties=species:S:1:pos:R\nH 0 0 0\n", 2, "triplets");
    expect_error(
        "1\nProperties=species:S:1:pos:X:3\nH 0 0 0\n",
        2,
        "type `X`",
    );
    expect_error(
        "1\nProperties=species:S:1:pos:R:2\nH 0 0\n",
        2,
        "expected R:3",
    );
    expect_error(
        "1\nProperties=species:S:1:pos:R:x\nH 0 0 0\n",
        2,
        "column count",
    );
    expect_error(
        "1\nProperties=pos:R:3\n0 0 0\n",
        2,
        "neither `species` nor `Z`",
    );
    expect_error("1\nProperties=species:S:1\nH\n", 2, "no `pos:R:3`");
    expect_error(
        "1\nProperties=species:S:1:pos:R:3:species:S:1\nH 0 0 0 H\n",
        2,
        "appears twice",
    );
    expect_error(
        "1\nProperties=species:S:1:pos:R:3:numbers:I:1\nH 0 0 0 1\n",
        2,
        "`numbers` is ambiguous",
    );
    expect_error(
        "1\nProperties=\"species:S:1:pos:R:3:my forces:R:1\"\nH 0 0 0 1\n",
        2,
        "holds a space",
    );
    expect_error(
        "1\nProperties=species:S:1:pos:R:3:move_mask:L:1\nH 0 0 0 maybe\n",
        3,
        "expected T or F",
    );
    expect_error(
        "1\nProperties=species:S:1:pos:R:3:tags:I:1\nH 0 0 0 1.5\n",
        3,
        "expected an integer",
    );
    expect_error(
        "1\nProperties=species:S:1:pos:R:3:move_mask:L:3\nH 0 0 0 T F T\n",
        3,
        "FixCartesian",
    );
}

#[test]
fn bad_lattice() {
    expect_error(
        "1\nLattice=\"1 0 0 0 1 0 0 0\" Properties=species:S:1:pos:R:3\nH 0 0 0\n",
        2,
        "Lattice must be nine finite numbers",
    );
    expect_error("1\nLattice=\"1 0 0 0 1 0 0 0 x\"\nH 0 0 0\n", 2, "Lattice");
    expect_error(
        "1\nLattice=\"1 0 0 0 1 0 0 0 inf\"\nH 0 0 0\n",
        2,
        "Lattice",
    );
    // A singular cell on periodic axes.
    expect_error(
        "1\nLattice=\"1 0 0 2 0 0 0 0 1\" pbc=\"T T T\"\nH 0 0 0\n",
        2,
        "singular",
    );
    expect_error("1\npbc=\"T T\"\nH 0 0 0\n", 2, "pbc must be three");
    expect_error("1\npbc=\"T T T\"\nH 0 0 0\n", 2, "no cell");
}

#[test]
fn malformed_quoted_value() {
    expect_error(
        "1\nLattice=\"1 0 0 0 1 0 0 0 1 Properties=species:S:1:pos:R:3\nH 0 0 0\n",
        2,
        "not closed",
    );
    expect_error("1\nnote={open\nH 0 0 0\n", 2, "expected a closing }");
    expect_error("1\nnote=x\\\nH 0 0 0\n", 2, "lone backslash");
    expect_error("1\n=5\nH 0 0 0\n", 2, "without a key");
    expect_error("1\n\"\"=5\nH 0 0 0\n", 2, "without a key");
}

#[test]
fn errors_in_later_frames_name_their_own_lines() {
    let text = format!("1\n{GOOD_HEADER}\nH 0 0 0\n\n1\n{GOOD_HEADER}\nH 0 0 x\n");
    expect_error(&text, 7, "found `x`");
}

#[test]
fn unreadable_and_empty_files() -> Result<(), Box<dyn std::error::Error>> {
    let missing = std::path::Path::new("/nonexistent/curvhop/none.xyz");
    match read_file(missing) {
        Err(ReadError::Io { path, .. }) => assert_eq!(path, missing),
        other => panic!("expected an io error, got {other:?}"),
    }
    let shown = read_file(missing).err().map(|e| e.to_string());
    assert!(shown.is_some_and(|s| s.contains("/nonexistent/curvhop/none.xyz")));

    let directory = std::env::temp_dir().join(format!("atoms-io-errors-{}", std::process::id()));
    std::fs::create_dir_all(&directory)?;
    let empty = directory.join("empty.xyz");
    std::fs::write(&empty, "\n\n")?;
    let error = read_first(&empty).err().map(|e| e.to_string());
    assert!(
        error.as_deref().is_some_and(|s| s.ends_with(
            ":1: the file holds no structure (expected an atom count on the first line)"
        )),
        "{error:?}"
    );
    let binary = directory.join("binary.xyz");
    std::fs::write(&binary, b"1\ncomment\nH 0 0 \xff\n")?;
    let error = read_first(&binary).err().map(|e| e.to_string());
    assert!(
        error
            .as_deref()
            .is_some_and(|s| s.contains("binary.xyz:3: the file is not UTF-8")),
        "{error:?}"
    );
    std::fs::remove_dir_all(&directory)?;
    Ok(())
}
