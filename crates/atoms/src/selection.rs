//! Atom selections: the one grammar of every key and flag that names atoms.
//!
//! `--subsystem SEL`, `--constrain atoms:SEL`, `[search] molecules`,
//! `[moves] subsystems`, `[moves] constrain = ["atoms:SEL"]` and a composite
//! model's `[[potential.parts]] atoms` all take this grammar (indices
//! 0-based, whitespace around items ignored):
//!
//! | text               | selects                                              |
//! | ------------------ | ---------------------------------------------------- |
//! | `all`              | every atom                                           |
//! | `fixed`            | atoms marked fixed (`move_mask` false)               |
//! | `free`             | atoms that may move                                  |
//! | `tag:0`, `tag:0-2,5`, `tag:-1` | atoms whose tag is listed (inclusive ranges; a leading `-` is a negative tag) |
//! | `index:0-3,7`      | atoms 0, 1, 2, 3 and 7 (inclusive ranges)            |
//! | `element:C,H`      | atoms of the listed elements (symbols)               |
//!
//! ```
//! use curvhop_atoms::{Selection, Structure};
//!
//! let water = Structure::new(vec![8, 1, 1], vec![[0.0; 3]; 3]);
//! let hydrogens: Selection = "element:H".parse()?;
//! assert_eq!(hydrogens.indices(&water)?, vec![1, 2]);
//! // Lists are kept as sorted, merged ranges: one value per set of atoms.
//! let first: Selection = "index:1, 0".parse()?;
//! assert_eq!(first.to_string(), "index:0-1");
//! # Ok::<(), curvhop_atoms::SelectionError>(())
//! ```
//!
//! Parsing ([`str::parse`], also through serde, which reads and writes a
//! selection as its text) checks the syntax alone; [`Selection::indices`]
//! resolves it against a structure and rejects indices beyond it. Both
//! errors name the selection text, so a command line or config file error
//! points at what the user wrote.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::elements;
use crate::structure::Structure;

/// A selection that cannot be parsed or resolved.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SelectionError {
    /// The text is not a selection.
    #[error("invalid atom selection `{text}`: {reason}")]
    Syntax {
        /// The selection as written.
        text: String,
        /// What is wrong and what was expected.
        reason: String,
    },
    /// An index beyond the structure's atoms.
    #[error(
        "invalid atom selection `{text}`: index {index} is out of range for a structure of {n_atoms} atoms"
    )]
    IndexOutOfRange {
        /// The selection's text.
        text: String,
        /// The index.
        index: usize,
        /// The number of atoms.
        n_atoms: usize,
    },
}

impl SelectionError {
    /// What is wrong, without the selection's text (for messages that name it already).
    pub fn reason(&self) -> String {
        match self {
            SelectionError::Syntax { reason, .. } => reason.clone(),
            SelectionError::IndexOutOfRange { index, n_atoms, .. } => {
                format!("index {index} is out of range for a structure of {n_atoms} atoms")
            }
        }
    }
}

/// A parsed atom selection (see the module documentation for the grammar).
///
/// Tags and indices are sorted, merged, inclusive ranges, so two texts that
/// select the same atoms (`tag:0,1` and `tag:0-1`) are one value.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Selection {
    /// Every atom.
    All,
    /// Atoms marked fixed.
    Fixed,
    /// Atoms not marked fixed.
    Free,
    /// Atoms with a tag in one of these inclusive ranges.
    Tags(Vec<(i32, i32)>),
    /// Atoms in these inclusive index ranges.
    Indices(Vec<(usize, usize)>),
    /// Atoms of these atomic numbers (in the order written, without repeats).
    Elements(Vec<u8>),
}

/// Sorted, non-overlapping, non-adjacent ranges covering the same values.
fn merged<T: Ord + Copy>(mut ranges: Vec<(T, T)>, next: impl Fn(T) -> Option<T>) -> Vec<(T, T)> {
    ranges.sort_unstable();
    let mut out: Vec<(T, T)> = Vec::with_capacity(ranges.len());
    for (low, high) in ranges {
        match out.last_mut() {
            Some(last) if next(last.1).is_none_or(|after| low <= after) => {
                last.1 = last.1.max(high);
            }
            _ => out.push((low, high)),
        }
    }
    out
}

/// One list item `A` or `A-B` of integers; a leading `-` is a sign, not a range.
/// `noun` and `what` word the error: "{noun}`x` is not {what}".
fn parse_range<T: FromStr + Ord + Copy>(
    item: &str,
    noun: &str,
    what: &str,
) -> Result<(T, T), String> {
    let number = |s: &str| {
        s.trim()
            .parse::<T>()
            .map_err(|_| format!("{noun}`{}` is not {what}", s.trim()))
    };
    let split = item
        .char_indices()
        .skip(1)
        .find(|&(_, c)| c == '-')
        .map(|(at, _)| at);
    match split {
        None => {
            let value = number(item)?;
            Ok((value, value))
        }
        Some(at) => {
            let (low, high) = (number(&item[..at])?, number(&item[at + 1..])?);
            if low > high {
                Err(format!("range `{item}` runs backwards"))
            } else {
                Ok((low, high))
            }
        }
    }
}

impl Selection {
    /// Parse `text` (e.g. `tag:0`, `index:0-3,7`, `element:C,H`, `free`).
    pub fn parse(text: &str) -> Result<Self, SelectionError> {
        let error = |reason: String| SelectionError::Syntax {
            text: text.to_string(),
            reason,
        };
        let trimmed = text.trim();
        let (head, rest) = match trimmed.split_once(':') {
            Some((head, rest)) => (head.trim(), Some(rest)),
            None => (trimmed, None),
        };
        let items = || -> Result<Vec<&str>, SelectionError> {
            let Some(rest) = rest else {
                return Err(error(format!("`{head}` needs a list after `{head}:`")));
            };
            let items: Vec<&str> = rest.split(',').map(str::trim).collect();
            if items.iter().any(|item| item.is_empty()) {
                return Err(error(format!("empty item in the list after `{head}:`")));
            }
            Ok(items)
        };
        let no_list = |selection: Selection| match rest {
            None => Ok(selection),
            Some(_) => Err(error(format!("`{head}` takes no list"))),
        };
        match head {
            "all" => no_list(Selection::All),
            "fixed" => no_list(Selection::Fixed),
            "free" => no_list(Selection::Free),
            "tag" => items()?
                .iter()
                .map(|item| parse_range::<i32>(item, "tag ", "an integer").map_err(&error))
                .collect::<Result<_, _>>()
                .map(|ranges| Selection::Tags(merged(ranges, |t: i32| t.checked_add(1)))),
            "index" => items()?
                .iter()
                .map(|item| {
                    parse_range::<usize>(item, "", "a non-negative atom index").map_err(&error)
                })
                .collect::<Result<_, _>>()
                .map(|ranges| Selection::Indices(merged(ranges, |i: usize| i.checked_add(1)))),
            "element" => {
                let mut numbers: Vec<u8> = Vec::new();
                for item in items()? {
                    let Some(element) = elements::by_symbol(item) else {
                        return Err(error(format!("`{item}` is not a chemical symbol")));
                    };
                    if !numbers.contains(&element.number) {
                        numbers.push(element.number);
                    }
                }
                Ok(Selection::Elements(numbers))
            }
            _ => Err(error(
                "expected all, fixed, free, tag:K, index:I-J,K or element:X,Y".into(),
            )),
        }
    }

    /// The selected atoms of `structure`, ascending and without repeats.
    ///
    /// An index beyond the structure is an error; a selection that matches no
    /// atom is not (the caller decides whether empty is acceptable).
    pub fn indices(&self, structure: &Structure) -> Result<Vec<usize>, SelectionError> {
        let n = structure.len();
        let pick = |keep: &dyn Fn(usize) -> bool| (0..n).filter(|&i| keep(i)).collect();
        Ok(match self {
            Selection::All => (0..n).collect(),
            Selection::Fixed => pick(&|i| structure.fixed[i]),
            Selection::Free => pick(&|i| !structure.fixed[i]),
            Selection::Tags(ranges) => pick(&|i| {
                let tag = structure.tags[i];
                ranges
                    .iter()
                    .any(|&(low, high)| (low..=high).contains(&tag))
            }),
            Selection::Elements(numbers) => pick(&|i| numbers.contains(&structure.numbers[i])),
            Selection::Indices(ranges) => {
                let mut list = Vec::new();
                for &(first, last) in ranges {
                    if last >= n {
                        return Err(SelectionError::IndexOutOfRange {
                            text: self.to_string(),
                            index: last,
                            n_atoms: n,
                        });
                    }
                    list.extend(first..=last);
                }
                // Merged ranges are sorted and disjoint: the list is ascending.
                list
            }
        })
    }
}

/// Parse and resolve `text` against `structure` in one go.
pub fn select(structure: &Structure, text: &str) -> Result<Vec<usize>, SelectionError> {
    Selection::parse(text)?.indices(structure)
}

impl FromStr for Selection {
    type Err = SelectionError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Selection::parse(s)
    }
}

impl TryFrom<String> for Selection {
    type Error = SelectionError;

    fn try_from(text: String) -> Result<Self, Self::Error> {
        Selection::parse(&text)
    }
}

impl From<Selection> for String {
    fn from(selection: Selection) -> String {
        selection.to_string()
    }
}

impl fmt::Display for Selection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn list<T: fmt::Display>(items: impl Iterator<Item = T>) -> String {
            items.map(|x| x.to_string()).collect::<Vec<_>>().join(",")
        }
        fn ranges<T: fmt::Display + PartialEq>(ranges: &[(T, T)]) -> String {
            list(ranges.iter().map(|(a, b)| {
                if a == b {
                    a.to_string()
                } else {
                    format!("{a}-{b}")
                }
            }))
        }
        match self {
            Selection::All => f.write_str("all"),
            Selection::Fixed => f.write_str("fixed"),
            Selection::Free => f.write_str("free"),
            Selection::Tags(tags) => write!(f, "tag:{}", ranges(tags)),
            Selection::Indices(indices) => write!(f, "index:{}", ranges(indices)),
            Selection::Elements(numbers) => write!(
                f,
                "element:{}",
                list(
                    numbers
                        .iter()
                        .map(|&z| elements::by_number(z).map_or("?", |e| e.symbol))
                )
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample() -> Structure {
        // CH4 over two fixed Ag atoms, tags as ASE's surface builders set them.
        let positions = (0..7).map(|i| [i as f64, 0.0, 0.0]).collect();
        let mut s = Structure::new(vec![6, 1, 1, 1, 1, 47, 47], positions);
        s.fixed = vec![false, false, false, false, false, true, true];
        s.tags = vec![0, 0, 0, 0, 0, 1, -2];
        s
    }

    fn check(text: &str, expected: &[usize]) {
        match select(&sample(), text) {
            Ok(found) => assert_eq!(found, expected, "selection `{text}`"),
            Err(error) => panic!("selection `{text}` failed: {error}"),
        }
    }

    #[test]
    fn every_form_of_the_grammar() {
        check("all", &[0, 1, 2, 3, 4, 5, 6]);
        check("fixed", &[5, 6]);
        check(" free ", &[0, 1, 2, 3, 4]);
        check("tag:0", &[0, 1, 2, 3, 4]);
        check("tag:1, -2", &[5, 6]);
        check("tag:0-1", &[0, 1, 2, 3, 4, 5]);
        check("tag:-3--1", &[6]);
        check("index:0-2,6", &[0, 1, 2, 6]);
        check("index:3,1-2,2", &[1, 2, 3]);
        check("element:H", &[1, 2, 3, 4]);
        check("element:Ag,C", &[0, 5, 6]);
        check("tag:7", &[]);
    }

    #[test]
    fn errors_name_the_selection_and_the_problem() {
        let cases = [
            ("", "expected all"),
            ("atoms", "expected all"),
            ("tags:0", "expected all"),
            ("tag:x", "not an integer"),
            ("tag:", "empty item"),
            ("tag", "needs a list"),
            ("index:3-1", "backwards"),
            ("index:a", "not a non-negative"),
            ("index:-1", "not a non-negative"),
            ("element:Xx", "not a chemical symbol"),
            ("all:1", "takes no list"),
        ];
        for (text, reason) in cases {
            match Selection::parse(text) {
                Ok(s) => panic!("`{text}` parsed as {s:?}"),
                Err(SelectionError::Syntax { text: t, reason: r }) => {
                    assert_eq!(t, text);
                    assert!(r.contains(reason), "{text}: {r}");
                }
                Err(other) => panic!("{text}: {other}"),
            }
        }
        let out_of_range = select(&sample(), "index:2-7");
        assert!(
            matches!(
                &out_of_range,
                Err(SelectionError::IndexOutOfRange {
                    index: 7,
                    n_atoms: 7,
                    ..
                })
            ),
            "{out_of_range:?}"
        );
        if let Err(error) = out_of_range {
            assert!(
                error.to_string().contains("index 7 is out of range"),
                "{error}"
            );
        }
    }

    #[test]
    fn display_round_trips() -> Result<(), SelectionError> {
        for text in [
            "all",
            "fixed",
            "free",
            "tag:0,3",
            "tag:-1,2-3",
            "index:0-3,7",
            "element:C,H",
        ] {
            let parsed = Selection::parse(text)?;
            assert_eq!(parsed.to_string(), text);
            assert_eq!(Selection::parse(&parsed.to_string())?, parsed);
        }
        // One value per set of atoms.
        assert_eq!(Selection::parse("tag:0,1")?, Selection::parse("tag:0-1")?);
        assert_eq!(Selection::parse("index:3,1-2,2")?.to_string(), "index:1-3");
        Ok(())
    }

    #[test]
    fn serde_reads_and_writes_the_text() -> Result<(), serde_json::Error> {
        let selection: Selection = serde_json::from_str("\"tag:0, 2-3\"")?;
        assert_eq!(selection, Selection::Tags(vec![(0, 0), (2, 3)]));
        assert_eq!(serde_json::to_string(&selection)?, "\"tag:0,2-3\"");
        assert!(serde_json::from_str::<Selection>("\"tag:q\"").is_err());
        Ok(())
    }

    /// Texts of the grammar with random lists, spacing and order.
    fn selection_text() -> impl Strategy<Value = String> {
        let tag = (-5i32..5, 0i32..4).prop_map(|(a, d)| {
            if d == 0 {
                a.to_string()
            } else {
                format!("{a}-{}", a + d)
            }
        });
        let index = (0usize..20, 0usize..4).prop_map(|(a, d)| {
            if d == 0 {
                a.to_string()
            } else {
                format!("{a} - {}", a + d)
            }
        });
        let element = prop::sample::select(vec!["H", "C", "N", "O", "Ag", "Au"]);
        prop_oneof![
            Just("all".to_string()),
            Just(" fixed".to_string()),
            Just("free ".to_string()),
            prop::collection::vec(tag, 1..5).prop_map(|items| format!("tag:{}", items.join(","))),
            prop::collection::vec(index, 1..5)
                .prop_map(|items| format!("index: {}", items.join(" ,"))),
            prop::collection::vec(element, 1..4)
                .prop_map(|items| format!("element:{}", items.join(","))),
        ]
    }

    proptest! {
        #[test]
        fn parse_of_display_is_the_same_selection(text in selection_text()) {
            let parsed = Selection::parse(&text).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let shown = parsed.to_string();
            let again = Selection::parse(&shown).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(&again, &parsed);
            prop_assert_eq!(again.to_string(), shown);
            // The same atoms either way.
            let s = {
                let n = 24;
                let mut s = Structure::new(vec![1; n], vec![[0.0; 3]; n]);
                s.tags = (0..n).map(|i| i as i32 - 8).collect();
                s
            };
            prop_assert_eq!(parsed.indices(&s).ok(), again.indices(&s).ok());
        }
    }
}
