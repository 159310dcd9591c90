//! Atom selections as the command line and config files write them:
//! `all`, `tag:K` (or `tag:0,2-3`), `index:0-3,7`, `element:C,H`, `fixed`, `free`.

use std::fmt;
use std::str::FromStr;

use atoms::Structure;
use serde::{Deserialize, Serialize};

/// A selection that does not parse or selects an atom that does not exist.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectionError {
    /// The text is not a selection.
    #[error(
        "`{text}` is not an atom selection: expected all, tag:K, index:0-3,7, element:C,H, fixed or free ({reason})"
    )]
    Syntax {
        /// The text given.
        text: String,
        /// What is wrong.
        reason: String,
    },
    /// An index beyond the structure's atoms.
    #[error("selection `{text}` names atom {index}, but the structure has {n_atoms} atoms")]
    IndexOutOfRange {
        /// The selection's text.
        text: String,
        /// The index.
        index: usize,
        /// The number of atoms.
        n_atoms: usize,
    },
}

/// Which atoms: parsed from `all`, `tag:K`, `index:…`, `element:…`, `fixed` or `free`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Selection {
    /// Every atom.
    All,
    /// Atoms whose tag is in the list.
    Tags(Vec<i32>),
    /// Atoms with these 0-based indices.
    Indices(Vec<usize>),
    /// Atoms of these elements (atomic numbers).
    Elements(Vec<u8>),
    /// Atoms marked fixed.
    Fixed,
    /// Atoms that may move.
    Free,
}

fn ranges(text: &str, list: &str) -> Result<Vec<i64>, SelectionError> {
    let syntax = |reason: String| SelectionError::Syntax {
        text: text.to_string(),
        reason,
    };
    let mut values = Vec::new();
    for part in list.split(',') {
        let part = part.trim();
        if part.is_empty() {
            return Err(syntax("empty list entry".into()));
        }
        // A leading minus is a negative tag, not a range.
        let (first, rest) = part.split_at(1);
        let (low, high) = match rest.find('-') {
            Some(at) => (
                format!("{first}{}", &rest[..at]),
                rest[at + 1..].to_string(),
            ),
            None => (part.to_string(), part.to_string()),
        };
        let parse = |s: &str| {
            s.trim()
                .parse::<i64>()
                .map_err(|_| syntax(format!("`{s}` is not an integer")))
        };
        let (low, high) = (parse(&low)?, parse(&high)?);
        if high < low {
            return Err(syntax(format!("range {low}-{high} is empty")));
        }
        if high - low > 1_000_000 {
            return Err(syntax(format!("range {low}-{high} is too long")));
        }
        values.extend(low..=high);
    }
    values.sort_unstable();
    values.dedup();
    Ok(values)
}

impl FromStr for Selection {
    type Err = SelectionError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let trimmed = text.trim();
        let syntax = |reason: &str| SelectionError::Syntax {
            text: text.to_string(),
            reason: reason.to_string(),
        };
        match trimmed {
            "all" => return Ok(Selection::All),
            "fixed" => return Ok(Selection::Fixed),
            "free" => return Ok(Selection::Free),
            _ => {}
        }
        let Some((kind, list)) = trimmed.split_once(':') else {
            return Err(syntax("no `kind:` prefix"));
        };
        match kind.trim() {
            "tag" => {
                let tags = ranges(text, list)?;
                let tags = tags
                    .into_iter()
                    .map(|t| i32::try_from(t).map_err(|_| syntax("tag out of range")))
                    .collect::<Result<Vec<_>, _>>()?;
                Ok(Selection::Tags(tags))
            }
            "index" => {
                let indices = ranges(text, list)?;
                let indices = indices
                    .into_iter()
                    .map(|i| usize::try_from(i).map_err(|_| syntax("indices are ≥ 0")))
                    .collect::<Result<Vec<_>, _>>()?;
                Ok(Selection::Indices(indices))
            }
            "element" => {
                let mut numbers = Vec::new();
                for symbol in list.split(',') {
                    let symbol = symbol.trim();
                    match atoms::elements::by_symbol(symbol) {
                        Some(element) => numbers.push(element.number),
                        None => {
                            return Err(syntax(&format!("`{symbol}` is not an element symbol")));
                        }
                    }
                }
                numbers.sort_unstable();
                numbers.dedup();
                Ok(Selection::Elements(numbers))
            }
            other => Err(syntax(&format!(
                "unknown kind `{other}` (tag, index, element)"
            ))),
        }
    }
}

impl TryFrom<String> for Selection {
    type Error = SelectionError;

    fn try_from(text: String) -> Result<Self, Self::Error> {
        text.parse()
    }
}

impl From<Selection> for String {
    fn from(selection: Selection) -> String {
        selection.to_string()
    }
}

fn join<T: fmt::Display>(values: &[T]) -> String {
    values
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

impl fmt::Display for Selection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Selection::All => f.write_str("all"),
            Selection::Fixed => f.write_str("fixed"),
            Selection::Free => f.write_str("free"),
            Selection::Tags(tags) => write!(f, "tag:{}", join(tags)),
            Selection::Indices(indices) => write!(f, "index:{}", join(indices)),
            Selection::Elements(numbers) => {
                let symbols: Vec<&str> = numbers
                    .iter()
                    .map(|&z| atoms::elements::by_number(z).map_or("X", |e| e.symbol))
                    .collect();
                write!(f, "element:{}", symbols.join(","))
            }
        }
    }
}

impl Selection {
    /// The selected atoms of `structure`, ascending.
    pub fn atoms(&self, structure: &Structure) -> Result<Vec<usize>, SelectionError> {
        let n = structure.len();
        let pick = |keep: &dyn Fn(usize) -> bool| (0..n).filter(|&i| keep(i)).collect();
        Ok(match self {
            Selection::All => (0..n).collect(),
            Selection::Fixed => pick(&|i| structure.fixed[i]),
            Selection::Free => pick(&|i| !structure.fixed[i]),
            Selection::Tags(tags) => pick(&|i| tags.contains(&structure.tags[i])),
            Selection::Elements(numbers) => pick(&|i| numbers.contains(&structure.numbers[i])),
            Selection::Indices(indices) => {
                if let Some(&index) = indices.iter().find(|&&i| i >= n) {
                    return Err(SelectionError::IndexOutOfRange {
                        text: self.to_string(),
                        index,
                        n_atoms: n,
                    });
                }
                indices.clone()
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints_every_kind() -> Result<(), SelectionError> {
        for text in [
            "all",
            "fixed",
            "free",
            "tag:0",
            "tag:-1,2,3",
            "index:0,1,2,3,7",
            "element:C,H",
        ] {
            let selection: Selection = text.parse()?;
            assert_eq!(selection.to_string().parse::<Selection>()?, selection);
        }
        assert_eq!(
            "index:0-3,7".parse::<Selection>()?,
            Selection::Indices(vec![0, 1, 2, 3, 7])
        );
        assert_eq!(
            "tag:1-3".parse::<Selection>()?,
            Selection::Tags(vec![1, 2, 3])
        );
        assert_eq!(
            "element:H,C".parse::<Selection>()?,
            Selection::Elements(vec![1, 6])
        );
        Ok(())
    }

    #[test]
    fn bad_selections_are_errors() {
        for text in [
            "",
            "tags:0",
            "index:a",
            "index:3-1",
            "element:Xx",
            "index:-1",
        ] {
            assert!(text.parse::<Selection>().is_err(), "{text}");
        }
        let water = Structure::new(vec![8, 1, 1], vec![[0.0; 3]; 3]);
        let selection = Selection::Indices(vec![5]);
        assert!(matches!(
            selection.atoms(&water),
            Err(SelectionError::IndexOutOfRange { index: 5, .. })
        ));
    }
}
