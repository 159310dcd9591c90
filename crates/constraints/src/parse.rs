//! Constraints as users write them (`--constrain stretches`, `stretch:3-7`).

use std::fmt;
use std::str::FromStr;

use atoms::Selection;
use internals::Kind;
use serde::{Deserialize, Serialize};

use crate::error::ConstraintError;

/// One constraint (the WHAT of `--constrain WHAT`).
///
/// | text                    | meaning                                              |
/// | ----------------------- | ---------------------------------------------------- |
/// | `stretches`             | every covalent bond length                           |
/// | `bends`                 | every valence angle                                  |
/// | `linear_bends`          | every linear-bend pair                               |
/// | `torsions`              | every dihedral angle                                 |
/// | `out_of_planes`         | every out-of-plane angle                             |
/// | `stretch:i-j`           | the distance i–j (added as a primitive if no bond)   |
/// | `bend:i-j-k`            | the angle i–j–k at j                                 |
/// | `torsion:i-j-k-l`       | the dihedral i–j–k–l                                 |
/// | `out_of_plane:o-c-p-q`  | the out-of-plane angle of c→o against c, p, q        |
/// | `translations`          | the subsystems' centre-of-mass translations          |
/// | `rotations`             | the subsystems' rotations                            |
/// | `atoms:SEL`             | Cartesian: the selected atoms do not move at all     |
///
/// SEL is an atom selection ([`atoms::selection`]). Serde reads and writes a
/// constraint as its text, so a config file's `constrain = ["stretches"]`
/// is parsed once, where it is read.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Constraint {
    /// Every primitive of a kind (stretches: covalent bonds, not the
    /// auxiliary bonds that join fragments).
    AllOf(Kind),
    /// One primitive over these atoms (global indices, in the order given).
    Primitive {
        /// Its kind.
        kind: Kind,
        /// Its atoms.
        atoms: Vec<usize>,
    },
    /// Subsystem translations are not moved.
    Translations,
    /// Subsystem rotations are not moved.
    Rotations,
    /// These atoms are excluded from the coordinates (kept where they are).
    Atoms(Selection),
}

impl Constraint {
    /// Parse one constraint (see the table in the type's documentation).
    pub fn parse(text: &str) -> Result<Self, ConstraintError> {
        let error = |reason: String| ConstraintError::Parse {
            text: text.to_string(),
            reason,
        };
        let trimmed = text.trim();
        let plural = [
            ("stretches", Kind::Stretch),
            ("bends", Kind::Bend),
            ("linear_bends", Kind::LinearBend),
            ("torsions", Kind::Torsion),
            ("out_of_planes", Kind::OutOfPlane),
        ];
        if let Some((_, kind)) = plural.iter().find(|(name, _)| *name == trimmed) {
            return Ok(Constraint::AllOf(*kind));
        }
        match trimmed {
            "translations" => return Ok(Constraint::Translations),
            "rotations" => return Ok(Constraint::Rotations),
            _ => {}
        }
        let Some((head, rest)) = trimmed.split_once(':') else {
            return Err(error(
                "expected stretches, bends, linear_bends, torsions, out_of_planes, \
                 translations, rotations, stretch:I-J, bend:I-J-K, torsion:I-J-K-L, \
                 out_of_plane:I-J-K-L or atoms:SEL"
                    .into(),
            ));
        };
        if head == "atoms" {
            return Selection::parse(rest)
                .map(Constraint::Atoms)
                .map_err(|e| error(e.to_string()));
        }
        let (kind, count) = match head {
            "stretch" => (Kind::Stretch, 2),
            "bend" => (Kind::Bend, 3),
            "torsion" => (Kind::Torsion, 4),
            "out_of_plane" => (Kind::OutOfPlane, 4),
            _ => {
                return Err(error(format!(
                    "unknown constraint `{head}`: expected stretch, bend, torsion, out_of_plane or atoms"
                )));
            }
        };
        let atoms: Vec<usize> = rest
            .split('-')
            .map(|a| {
                a.trim()
                    .parse::<usize>()
                    .map_err(|_| error(format!("`{a}` is not an atom index")))
            })
            .collect::<Result<_, _>>()?;
        if atoms.len() != count {
            return Err(error(format!(
                "a {head} needs {count} atom indices joined by `-`, got {}",
                atoms.len()
            )));
        }
        let mut sorted = atoms.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != atoms.len() {
            return Err(error("an atom appears twice".into()));
        }
        Ok(Constraint::Primitive { kind, atoms })
    }
}

impl FromStr for Constraint {
    type Err = ConstraintError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Constraint::parse(text)
    }
}

impl TryFrom<String> for Constraint {
    type Error = ConstraintError;

    fn try_from(text: String) -> Result<Self, Self::Error> {
        Constraint::parse(&text)
    }
}

impl From<Constraint> for String {
    fn from(constraint: Constraint) -> String {
        constraint.to_string()
    }
}

impl fmt::Display for Constraint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Constraint::AllOf(kind) => match kind {
                Kind::Stretch => f.write_str("stretches"),
                Kind::Bend => f.write_str("bends"),
                Kind::LinearBend => f.write_str("linear_bends"),
                Kind::Torsion => f.write_str("torsions"),
                Kind::OutOfPlane => f.write_str("out_of_planes"),
            },
            Constraint::Primitive { kind, atoms } => {
                let list: Vec<String> = atoms.iter().map(usize::to_string).collect();
                write!(f, "{}:{}", kind.name(), list.join("-"))
            }
            Constraint::Translations => f.write_str("translations"),
            Constraint::Rotations => f.write_str("rotations"),
            Constraint::Atoms(selection) => write!(f, "atoms:{selection}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_form_parses_and_prints_back() -> Result<(), ConstraintError> {
        for text in [
            "stretches",
            "bends",
            "linear_bends",
            "torsions",
            "out_of_planes",
            "translations",
            "rotations",
            "stretch:3-7",
            "bend:1-2-3",
            "torsion:0-1-2-3",
            "out_of_plane:4-0-1-2",
            "atoms:element:Ag",
            "atoms:index:0-3,7",
        ] {
            let c = Constraint::parse(text)?;
            assert_eq!(c.to_string(), text);
        }
        Ok(())
    }

    #[test]
    fn errors_name_the_text_and_what_was_expected() {
        for (text, reason) in [
            ("bonds", "expected stretches"),
            ("stretch:1", "needs 2 atom indices"),
            ("bend:1-x-3", "`x` is not an atom index"),
            ("torsion:1-2-2-3", "appears twice"),
            ("angle:1-2-3", "unknown constraint `angle`"),
            ("atoms:tag:q", "not an integer"),
        ] {
            match Constraint::parse(text) {
                Ok(c) => panic!("`{text}` parsed as {c:?}"),
                Err(ConstraintError::Parse { text: t, reason: r }) => {
                    assert_eq!(t, text);
                    assert!(r.contains(reason), "{text}: {r}");
                }
                Err(other) => panic!("{other}"),
            }
        }
    }
}
