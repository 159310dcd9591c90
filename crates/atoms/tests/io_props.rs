//! Property tests of extended XYZ: write → read is the identity, and no
//! input, however broken, makes the reader panic.

use curvhop_atoms::io::{parse, to_extxyz_string, write_extxyz};
use curvhop_atoms::{Cell, InfoValue, PerAtom, Structure};
use proptest::prelude::*;

/// Coordinates as they come: full 17-digit reals, short decimals, tiny values.
fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        -60.0..60.0f64,
        (-6000i32..6000).prop_map(|i| f64::from(i) / 100.0),
        (-1000i32..1000).prop_map(|i| f64::from(i) * 1e-13),
        Just(-0.0),
    ]
}

/// Any real an info value or array may hold, except NaN (NaN ≠ NaN).
fn real() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => any::<f64>().prop_filter("not NaN", |x| !x.is_nan()),
        2 => coordinate(),
        1 => Just(f64::INFINITY),
        1 => (-100i32..100).prop_map(f64::from),
    ]
}

/// Strings with spaces, quotes, backslashes, brackets, commas, line breaks,
/// non-ASCII letters, and words that look like numbers or booleans.
fn text() -> impl Strategy<Value = String> {
    prop_oneof![
        "[ -~]{0,16}",
        "[a-z \"'\\\\{}\\[\\],=\t\né]{0,12}",
        prop::sample::select(vec![
            "T",
            "F",
            "True",
            "false",
            "5",
            "-2.5",
            "1 2 3",
            "1,2",
            "nan",
            "inf",
            "",
            " ",
            "_JSON",
            "_JSON 5",
            "a=b",
            "1_000",
            "x\\",
            "\"",
            "two words",
        ])
        .prop_map(String::from),
    ]
}

fn info_value() -> impl Strategy<Value = InfoValue> {
    prop_oneof![
        any::<bool>().prop_map(InfoValue::Bool),
        any::<i64>().prop_map(InfoValue::Int),
        real().prop_map(InfoValue::Real),
        text().prop_map(InfoValue::Str),
        prop::collection::vec(any::<bool>(), 1..5).prop_map(InfoValue::BoolArray),
        prop::collection::vec(any::<i64>(), 1..5).prop_map(InfoValue::IntArray),
        prop::collection::vec(real(), 1..10).prop_map(InfoValue::RealArray),
    ]
}

fn info_key() -> impl Strategy<Value = String> {
    prop_oneof![
        "[A-Za-z_][A-Za-z0-9_]{0,8}",
        "[a-z][a-z \"=-]{1,6}",
        prop::sample::select(vec!["energy", "stress", "uid", "comment", "smiles", "PBC"])
            .prop_map(String::from),
    ]
    .prop_filter("reserved keys are written from the structure", |k| {
        !matches!(k.as_str(), "Lattice" | "Properties" | "pbc")
    })
}

/// Info entries; ASE keeps `uid` a string whatever it holds, so it only gets strings.
fn info() -> impl Strategy<Value = std::collections::BTreeMap<String, InfoValue>> {
    prop::collection::btree_map(info_key(), info_value(), 0..5).prop_flat_map(|info| {
        text().prop_map(move |value| {
            let mut info = info.clone();
            let uid = info.keys().find(|k| k.eq_ignore_ascii_case("uid")).cloned();
            if let Some(key) = uid {
                info.insert(key, InfoValue::Str(value.replace('\n', " ")));
            }
            info
        })
    })
}

fn per_atom(n: usize) -> impl Strategy<Value = PerAtom> {
    (1usize..4).prop_flat_map(move |columns| {
        let count = n * columns;
        prop_oneof![
            prop::collection::vec(real(), count)
                .prop_map(move |values| PerAtom::Real { columns, values }),
            prop::collection::vec(any::<i64>(), count)
                .prop_map(move |values| PerAtom::Int { columns, values }),
            prop::collection::vec(any::<bool>(), count)
                .prop_map(move |values| PerAtom::Bool { columns, values }),
            prop::collection::vec("[!-~é]{1,6}", count)
                .prop_map(move |values| PerAtom::Str { columns, values }),
        ]
    })
}

fn array_name() -> impl Strategy<Value = String> {
    prop_oneof!["[a-z][a-z0-9_.-]{0,7}", Just("forces".to_string())].prop_filter(
        "reserved column names",
        |name| {
            !matches!(
                name.as_str(),
                "species" | "pos" | "move_mask" | "tags" | "symbols" | "positions" | "numbers"
            )
        },
    )
}

/// A cell with lattice vectors of 2–20 Å, possibly strongly sheared.
fn cell() -> impl Strategy<Value = Cell> {
    (
        prop::array::uniform3(2.0..20.0f64),
        prop::array::uniform3(-15.0..15.0f64),
        prop::array::uniform3(-0.5..0.5f64),
    )
        .prop_map(|(diagonal, lower, upper)| {
            Cell::new([
                [diagonal[0], upper[0], upper[1]],
                [lower[0], diagonal[1], upper[2]],
                [lower[1], lower[2], diagonal[2]],
            ])
        })
}

fn structure() -> impl Strategy<Value = Structure> {
    (0usize..7).prop_flat_map(|n| {
        (
            prop::collection::vec(1u8..=96, n),
            prop::collection::vec(prop::array::uniform3(coordinate()), n),
            prop::option::of(cell()),
            prop::array::uniform3(any::<bool>()),
            prop::collection::vec(prop::bool::weighted(0.3), n),
            prop_oneof![
                Just(vec![0; n]),
                prop::collection::vec(-3i32..7, n),
                prop::collection::vec(any::<i32>(), n),
            ],
            info(),
            prop::collection::btree_map(array_name(), per_atom(n), 0..3),
        )
            .prop_map(
                |(numbers, positions, cell, pbc, fixed, tags, info, arrays)| Structure {
                    numbers,
                    positions,
                    pbc: if cell.is_some() { pbc } else { [false; 3] },
                    cell,
                    fixed,
                    tags,
                    info,
                    arrays,
                },
            )
    })
}

/// 256 cases in CI; `PROPTEST_CASES=…` asks for more when hunting bugs.
fn config() -> ProptestConfig {
    if std::env::var_os("PROPTEST_CASES").is_some() {
        ProptestConfig::default()
    } else {
        ProptestConfig::with_cases(256)
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn write_then_read_is_the_identity(frames in prop::collection::vec(structure(), 1..4)) {
        for frame in &frames {
            prop_assert!(frame.validate().is_ok());
        }
        let text = to_extxyz_string(&frames).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back = parse(&text, "random.extxyz");
        prop_assert!(back.is_ok(), "{:?}\n{}", back.err().map(|e| e.to_string()), text);
        let back = back.unwrap_or_default();
        prop_assert_eq!(back.len(), frames.len());
        for (read, written) in back.iter().zip(&frames) {
            prop_assert_eq!(read, written, "{}", text);
            // PartialEq treats 0.0 and -0.0 alike; the file must not.
            for (p, q) in read.positions.iter().zip(&written.positions) {
                for k in 0..3 {
                    prop_assert_eq!(p[k].to_bits(), q[k].to_bits());
                }
            }
        }
        // Writing through an io::Write gives the same text.
        let mut bytes = Vec::new();
        prop_assert!(write_extxyz(&mut bytes, &frames).is_ok());
        prop_assert_eq!(String::from_utf8(bytes).unwrap_or_default(), text);
    }
}

/// A small valid file to mutate.
const SEED_FILE: &str = "3\n\
Lattice=\"5.78 0.0 0.0 2.89 5.0 0.0 0.0 0.0 31.0\" Properties=species:S:1:pos:R:3:move_mask:L:1:tags:I:1:forces:R:3 energy=-1.5 note=\"a \\\"b\\\" c\" flags=\"T F\" pbc=\"T T F\"\n\
Ag 0.0 0.0 12.0 F 4 0.1 0.2 0.3\n\
C 1.5 2.5 14.0 T 0 -0.1 0.0 1e-3\n\
H 1.5 2.5 15.1 T 0 0.0 0.0 0.0\n\
2\n\
plain title\n\
O 0 0 0\n\
H 0 0 0.97\n";

/// One edit of a text: delete, insert, replace or duplicate a span.
#[derive(Clone, Debug)]
enum Edit {
    Delete(usize, usize),
    Insert(usize, String),
    Replace(usize, char),
    DuplicateLine(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    let piece = prop_oneof![
        "[ -~]{1,6}",
        prop::sample::select(vec![
            "\"",
            "'",
            "{",
            "[",
            "\\",
            "=",
            "\n",
            ":",
            "99999999999999999999",
            "-1",
            "nan",
            "1e400",
            "Properties=",
            "Lattice=\"1 2\"",
            ":R:3",
            ":L:3",
            "é",
            "\r\n",
            "\t",
        ])
        .prop_map(String::from),
    ];
    prop_oneof![
        (any::<usize>(), 1usize..8).prop_map(|(at, len)| Edit::Delete(at, len)),
        (any::<usize>(), piece).prop_map(|(at, text)| Edit::Insert(at, text)),
        (any::<usize>(), prop::char::range(' ', '~')).prop_map(|(at, c)| Edit::Replace(at, c)),
        any::<usize>().prop_map(Edit::DuplicateLine),
    ]
}

fn apply(text: &str, edit: &Edit) -> String {
    let chars: Vec<char> = text.chars().collect();
    let at = |i: usize| {
        if chars.is_empty() {
            0
        } else {
            i % (chars.len() + 1)
        }
    };
    match edit {
        Edit::Delete(i, len) => {
            let start = at(*i);
            let end = (start + len).min(chars.len());
            chars[..start].iter().chain(&chars[end..]).collect()
        }
        Edit::Insert(i, piece) => {
            let start = at(*i);
            let mut out: String = chars[..start].iter().collect();
            out.push_str(piece);
            out.extend(&chars[start..]);
            out
        }
        Edit::Replace(i, c) => {
            let mut chars = chars.clone();
            if !chars.is_empty() {
                let k = i % chars.len();
                chars[k] = *c;
            }
            chars.into_iter().collect()
        }
        Edit::DuplicateLine(i) => {
            let mut lines: Vec<&str> = text.split('\n').collect();
            let k = i % lines.len();
            lines.insert(k, lines[k]);
            lines.join("\n")
        }
    }
}

/// Whatever `parse` accepts, it can write and read back to the same text.
fn check_accepted(text: &str) -> Result<(), TestCaseError> {
    if let Ok(frames) = parse(text, "fuzz.xyz") {
        for frame in &frames {
            prop_assert!(frame.validate().is_ok());
        }
        let written = to_extxyz_string(&frames).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let again = parse(&written, "fuzz-again.xyz");
        prop_assert!(
            again.is_ok(),
            "{:?}\n{}",
            again.err().map(|e| e.to_string()),
            written
        );
        let rewritten = to_extxyz_string(&again.unwrap_or_default())
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(rewritten, written);
    }
    Ok(())
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_text_never_panics(text in "[ -~\n\t\"'{}\\[\\]=:\\\\é]{0,300}") {
        check_accepted(&text)?;
    }

    #[test]
    fn random_lines_never_panic(
        lines in prop::collection::vec(
            prop_oneof![
                "[0-9]{1,2}",
                "[A-Za-z]{1,2}( +-?[0-9.e]{1,6}){0,5}",
                "[A-Za-z=\" .:0-9TF]{0,40}",
            ],
            0..12,
        )
    ) {
        check_accepted(&lines.join("\n"))?;
    }

    #[test]
    fn mutated_files_never_panic(edits in prop::collection::vec(edit(), 1..6)) {
        let mut text = SEED_FILE.to_string();
        for edit in &edits {
            text = apply(&text, edit);
        }
        check_accepted(&text)?;
    }

    #[test]
    fn mutated_written_files_never_panic(
        frame in structure(),
        edits in prop::collection::vec(edit(), 1..4),
    ) {
        let mut text = to_extxyz_string(&[frame]).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for edit in &edits {
            text = apply(&text, edit);
        }
        check_accepted(&text)?;
    }
}

#[test]
fn seed_file_is_valid() -> Result<(), curvhop_atoms::ReadError> {
    let frames = parse(SEED_FILE, "seed.extxyz")?;
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[0].fixed, vec![true, false, false]);
    assert_eq!(
        frames[0].info.get("note"),
        Some(&InfoValue::Str("a \"b\" c".into()))
    );
    assert_eq!(
        frames[1].info.get("comment"),
        Some(&InfoValue::Str("plain title".into()))
    );
    Ok(())
}

/// Names ASE moves from `info`/`arrays` into a calculator's results, with
/// shape rules of their own; the ASE check sets only `energy` and `forces`.
const ASE_CALCULATOR_PROPERTIES: [&str; 15] = [
    "energy",
    "forces",
    "stress",
    "stresses",
    "dipole",
    "charges",
    "magmom",
    "magmoms",
    "free_energy",
    "energies",
    "dielectric_tensor",
    "born_effective_charges",
    "polarization",
    "virial",
    "charge",
];

/// What ASE must find in one written file, as JSON for the Python side.
fn expectation(frames: &[Structure]) -> serde_json::Value {
    use serde_json::{Value, json};
    let info_json = |value: &InfoValue| -> Value {
        match value {
            InfoValue::Bool(b) => json!({"bool": b}),
            InfoValue::Int(i) => json!({"int": i.to_string()}),
            InfoValue::Real(x) => json!({"real": atoms_repr(*x)}),
            InfoValue::Str(s) => json!({"str": s}),
            InfoValue::BoolArray(v) => json!({"bools": v}),
            InfoValue::IntArray(v) => {
                json!({"ints": v.iter().map(i64::to_string).collect::<Vec<_>>()})
            }
            InfoValue::RealArray(v) => {
                json!({"reals": v.iter().map(|&x| atoms_repr(x)).collect::<Vec<_>>()})
            }
        }
    };
    let array_json = |array: &PerAtom| -> Value {
        match array {
            PerAtom::Real { columns, values } => {
                json!({"kind": "real", "columns": columns, "values": values.iter().map(|&x| atoms_repr(x)).collect::<Vec<_>>()})
            }
            PerAtom::Int { columns, values } => {
                json!({"kind": "int", "columns": columns, "values": values.iter().map(i64::to_string).collect::<Vec<_>>()})
            }
            PerAtom::Bool { columns, values } => {
                json!({"kind": "bool", "columns": columns, "values": values})
            }
            PerAtom::Str { columns, values } => {
                json!({"kind": "str", "columns": columns, "values": values})
            }
        }
    };
    Value::Array(
        frames
            .iter()
            .map(|s| {
                json!({
                    "numbers": s.numbers,
                    "positions": s.positions.iter().flatten().map(|&x| atoms_repr(x)).collect::<Vec<_>>(),
                    "cell": s.cell.map(|c| c.vectors().iter().flatten().map(|&x| atoms_repr(x)).collect::<Vec<_>>()),
                    "pbc": s.pbc,
                    "fixed": (0..s.len()).filter(|&i| s.fixed[i]).collect::<Vec<_>>(),
                    "tags": s.tags,
                    "info": s.info.iter().map(|(k, v)| (k.clone(), info_json(v))).collect::<serde_json::Map<_, _>>(),
                    "arrays": s.arrays.iter().map(|(k, v)| (k.clone(), array_json(v))).collect::<serde_json::Map<_, _>>(),
                })
            })
            .collect(),
    )
}

/// Reals as exact strings for Python (`float()` of Rust's shortest repr is exact).
fn atoms_repr(x: f64) -> String {
    format!("{x:e}")
}

const ASE_CHECK: &str = r#"
import json, sys, glob, os
import numpy as np
import ase.io
from ase.constraints import FixAtoms
failures = 0
files = sorted(glob.glob(os.path.join(sys.argv[1], "*.extxyz")))
for path in files:
    expected = json.load(open(path[:-len(".extxyz")] + ".json"))
    def fail(what):
        global failures
        failures += 1
        print(f"{path}: {what}")
    try:
        frames = ase.io.read(path, ":")
    except Exception as error:
        fail(f"ASE cannot read it: {error!r}")
        continue
    if len(frames) != len(expected):
        fail(f"{len(frames)} frames, expected {len(expected)}")
        continue
    for index, (atoms, want) in enumerate(zip(frames, expected)):
        where = f"frame {index}"
        n = len(want["numbers"])
        if atoms.numbers.tolist() != want["numbers"]:
            fail(f"{where}: numbers {atoms.numbers.tolist()}")
        positions = np.array([float(x) for x in want["positions"]]).reshape(-1, 3)
        if not np.array_equal(atoms.positions.reshape(-1, 3), positions):
            fail(f"{where}: positions differ")
        if want["cell"] is None:
            if atoms.cell.any():
                fail(f"{where}: has a cell")
        elif not np.array_equal(atoms.cell[:], np.array([float(x) for x in want["cell"]]).reshape(3, 3)):
            fail(f"{where}: cell {atoms.cell[:]}")
        if atoms.pbc.tolist() != want["pbc"]:
            fail(f"{where}: pbc {atoms.pbc}")
        fixed = sorted(i for c in atoms.constraints if isinstance(c, FixAtoms) for i in c.index.tolist())
        if fixed != want["fixed"]:
            fail(f"{where}: fixed {fixed}")
        if atoms.get_tags().tolist() != want["tags"]:
            fail(f"{where}: tags {atoms.get_tags().tolist()}")
        results = atoms.calc.results if atoms.calc is not None else {}
        for key, typed in want["info"].items():
            if key in atoms.info:
                got = atoms.info[key]
            elif key in results:
                got = results[key]
            else:
                fail(f"{where}: info {key!r} missing")
                continue
            (kind, value), = typed.items()
            ok = False
            if kind == "bool":
                ok = isinstance(got, (bool, np.bool_)) and bool(got) == value
            elif kind == "int":
                ok = isinstance(got, (int, np.integer)) and int(got) == int(value)
            elif kind == "real":
                ok = isinstance(got, (float, np.floating)) and float(got) == float(value) and np.signbit(got) == np.signbit(float(value))
            elif kind == "str":
                ok = isinstance(got, str) and got == value
            elif kind == "bools":
                ok = isinstance(got, (list, np.ndarray)) and np.asarray(got).dtype == bool and np.asarray(got).tolist() == value
            elif kind == "ints":
                ok = isinstance(got, np.ndarray) and got.dtype.kind == "i" and got.tolist() == [int(v) for v in value]
            elif kind == "reals":
                ok = isinstance(got, np.ndarray) and got.dtype.kind == "f" and np.array_equal(got.ravel(), [float(v) for v in value])
            if not ok:
                fail(f"{where}: info {key!r} = {got!r}, expected {kind} {value!r}")
        for name, array in want["arrays"].items():
            got = atoms.arrays.get(name)
            if got is None:
                got = results.get(name)
            if got is None:
                fail(f"{where}: array {name!r} missing")
                continue
            got = np.asarray(got).reshape(n * array["columns"]) if n else np.asarray(got).ravel()
            kind = array["kind"]
            values = array["values"]
            if kind == "real":
                ok = got.dtype.kind == "f" and np.array_equal(got, [float(v) for v in values])
            elif kind == "int":
                ok = got.dtype.kind == "i" and got.tolist() == [int(v) for v in values]
            elif kind == "bool":
                ok = got.dtype == bool and got.tolist() == values
            else:
                ok = got.tolist() == values
            if not ok:
                fail(f"{where}: array {name!r} = {got!r}, expected {values!r}")
print(f"checked {len(files)} files, {failures} failures")
sys.exit(1 if failures or not files else 0)
"#;

/// ASE reads what curvhop writes, value for value. Needs Python with ASE:
/// `CURVHOP_PEER_PYTHON=/path/to/python cargo test -p curvhop-atoms --test io_props -- --ignored`.
#[test]
#[ignore = "needs Python with ASE; set CURVHOP_PEER_PYTHON"]
fn ase_reads_what_we_write() -> Result<(), Box<dyn std::error::Error>> {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let python = std::env::var("CURVHOP_PEER_PYTHON")
        .map_err(|_| "set CURVHOP_PEER_PYTHON to a Python interpreter that has ASE")?;
    let directory = std::env::temp_dir().join(format!("atoms-ase-check-{}", std::process::id()));
    std::fs::create_dir_all(&directory)?;
    let mut runner = TestRunner::deterministic();
    let frames_strategy = prop::collection::vec(structure(), 1..4);
    for file in 0..300 {
        let mut frames = frames_strategy
            .new_tree(&mut runner)
            .map_err(|e| e.to_string())?
            .current();
        for (k, frame) in frames.iter_mut().enumerate() {
            frame
                .info
                .retain(|key, _| !ASE_CALCULATOR_PROPERTIES.contains(&key.as_str()));
            frame
                .arrays
                .retain(|key, _| !ASE_CALCULATOR_PROPERTIES.contains(&key.as_str()));
            // ASE reads `I` columns as 32-bit integers.
            for array in frame.arrays.values_mut() {
                if let PerAtom::Int { values, .. } = array {
                    for v in values.iter_mut() {
                        *v = i64::from(*v as i32);
                    }
                }
            }
            if (file + k) % 2 == 0 {
                let n = frame.len();
                frame
                    .info
                    .insert("energy".into(), InfoValue::Real(-1.0 / (1.0 + file as f64)));
                frame.arrays.insert(
                    "forces".into(),
                    PerAtom::Real {
                        columns: 3,
                        values: (0..3 * n).map(|i| (i as f64 * 0.7).sin() / 3.0).collect(),
                    },
                );
            }
        }
        let stem = directory.join(format!("case{file:03}"));
        curvhop_atoms::io::write_file_atomic(&stem.with_extension("extxyz"), &frames)?;
        std::fs::write(
            stem.with_extension("json"),
            expectation(&frames).to_string(),
        )?;
    }
    let output = std::process::Command::new(&python)
        .arg("-c")
        .arg(ASE_CHECK)
        .arg(&directory)
        .output()?;
    let report = String::from_utf8_lossy(&output.stdout);
    println!("{report}{}", String::from_utf8_lossy(&output.stderr));
    if !output.status.success() {
        return Err(format!(
            "ASE disagrees (files kept in {}):\n{report}",
            directory.display()
        )
        .into());
    }
    std::fs::remove_dir_all(&directory)?;
    Ok(())
}
