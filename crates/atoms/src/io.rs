//! Extended XYZ and plain XYZ, read and written as ASE 3.2x does.
//!
//! The comment line is split the way `ase.io.extxyz.key_val_str_to_dict`
//! splits it (quotes `"…"`, `'…'`, `{…}`, `[…]`, backslash escapes, bare keys
//! meaning `T`) and values are typed in ASE's order: integers, then reals,
//! then booleans, then `_JSON …`, else a string. Three deliberate departures,
//! each making bad input an error rather than a silent surprise:
//!
//! - an unterminated quote, a trailing backslash, a `Properties` spec that
//!   does not match the columns, an `L` value other than T/F/True/False and a
//!   non-finite coordinate are errors (ASE truncates or guesses);
//! - a comment line without any `=` is a free-text title (plain XYZ), kept as
//!   `info["comment"]`, instead of ASE's one bare key per word;
//! - the species column may hold atomic numbers as well as symbols in any
//!   case (`C`, `ag`, `AU`, `79`).
//!
//! The writer produces ASE's layout (`%16.8f` columns, `Lattice` only with a
//! cell, `move_mask` only when an atom is fixed, `tags` only when a tag is
//! nonzero, `pbc` last) but writes a number in full (Python's `repr`) whenever
//! eight decimals would not read back to the same `f64`, so write → read is
//! the identity bit for bit and ASE still reads the file.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::cell::Cell;
use crate::elements;
use crate::structure::{InfoValue, PerAtom, Structure};

/// A file that could not be read as (extended) XYZ.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The text is not valid (extended) XYZ: the file, the 1-based line and what is wrong.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file name as given to [`parse`] or [`read_file`].
        file: String,
        /// The 1-based line number.
        line: usize,
        /// What is wrong and what was expected.
        message: String,
    },
    /// The file could not be opened or read.
    #[error("cannot read {}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        error: io::Error,
    },
}

impl ReadError {
    /// The file the error is about.
    pub fn file(&self) -> String {
        match self {
            ReadError::Parse { file, .. } => file.clone(),
            ReadError::Io { path, .. } => path.display().to_string(),
        }
    }

    /// The 1-based line number, for errors in the file's content.
    pub fn line(&self) -> Option<usize> {
        match self {
            ReadError::Parse { line, .. } => Some(*line),
            ReadError::Io { .. } => None,
        }
    }
}

/// Where in which file we are, for error messages.
struct Context<'a> {
    file: &'a str,
}

impl Context<'_> {
    fn error(&self, line: usize, message: impl Into<String>) -> ReadError {
        ReadError::Parse {
            file: self.file.to_string(),
            line,
            message: message.into(),
        }
    }
}

/// Read every frame of the (extended) XYZ text `text`; `source` names the file in error messages.
pub fn parse(text: &str, source: &str) -> Result<Vec<Structure>, ReadError> {
    let context = Context { file: source };
    let lines: Vec<&str> = text.lines().collect();
    let mut frames = Vec::new();
    let mut index = 0;
    let mut previous_count_line: Option<usize> = None;
    loop {
        // Blank lines between and after frames are skipped.
        while index < lines.len() && lines[index].trim().is_empty() {
            index += 1;
        }
        if index >= lines.len() {
            break;
        }
        let count_line = index + 1;
        let count_text = lines[index].trim();
        let count = match python_int(count_text).and_then(|c| usize::try_from(c).ok()) {
            Some(count) => count,
            None => {
                let hint = match previous_count_line {
                    Some(line) => {
                        format!(" (is the atom count of the frame at line {line} too small?)")
                    }
                    None => String::new(),
                };
                return Err(context.error(
                    count_line,
                    format!(
                        "expected the number of atoms (a non-negative integer), found `{}`{hint}",
                        shorten(count_text)
                    ),
                ));
            }
        };
        let Some(comment) = lines.get(index + 1) else {
            return Err(context.error(
                count_line,
                format!(
                    "the frame declares {count} atoms but the file ends before its comment line"
                ),
            ));
        };
        let available = lines.len() - (index + 2);
        if available < count {
            return Err(context.error(
                count_line,
                format!(
                    "the frame declares {count} atoms but the file ends after {available} atom lines"
                ),
            ));
        }
        let atom_lines = &lines[index + 2..index + 2 + count];
        frames.push(parse_frame(&context, comment, index + 1, atom_lines)?);
        previous_count_line = Some(count_line);
        index += 2 + count;
    }
    Ok(frames)
}

/// Read every frame of the (extended) XYZ file at `path`.
pub fn read_file(path: &Path) -> Result<Vec<Structure>, ReadError> {
    let bytes = std::fs::read(path).map_err(|error| ReadError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let name = path.display().to_string();
    match String::from_utf8(bytes) {
        Ok(text) => parse(&text, &name),
        Err(error) => {
            let valid = &error.as_bytes()[..error.utf8_error().valid_up_to()];
            let line = 1 + valid.iter().filter(|&&b| b == b'\n').count();
            Err(ReadError::Parse {
                file: name,
                line,
                message: "the file is not UTF-8 text".into(),
            })
        }
    }
}

/// Read the first frame of the (extended) XYZ file at `path`; an error if it holds none.
pub fn read_first(path: &Path) -> Result<Structure, ReadError> {
    read_file(path)?
        .into_iter()
        .next()
        .ok_or_else(|| ReadError::Parse {
            file: path.display().to_string(),
            line: 1,
            message: "the file holds no structure (expected an atom count on the first line)"
                .into(),
        })
}

/// The first 60 characters of `text`, for quoting bad input in messages.
fn shorten(text: &str) -> String {
    let mut short: String = text.chars().take(60).collect();
    if short.len() < text.len() {
        short.push('…');
    }
    short
}

// ---------------------------------------------------------------- comment line

/// One `key=value` or bare `key` of a comment line, after unquoting.
struct KeyValue {
    key: String,
    /// `None` for a bare key (ASE reads it as `T`).
    value: Option<String>,
}

/// Split a comment line into key=value pairs exactly as ASE's
/// `key_val_str_to_dict` does, except that an unterminated quote or a
/// trailing backslash is an error.
///
/// Like ASE, an empty value (`a=""`) followed by a space does not end the
/// pair: `a="" b=1` is one pair, `a` = `b=1`. The writer therefore never
/// puts an empty value anywhere but last.
fn split_key_values(line: &str) -> Result<Vec<KeyValue>, String> {
    // Each pair is a list of segments separated by `=`: key, value, and any
    // further `=`-separated pieces, which ASE joins back into the value.
    let mut pairs: Vec<Vec<String>> = vec![vec![String::new()]];
    let mut closing: Option<char> = None;
    let mut escaped = false;
    let push = |pairs: &mut Vec<Vec<String>>, c: char| {
        if let Some(segment) = pairs.last_mut().and_then(|p| p.last_mut()) {
            segment.push(c);
        }
    };
    for c in line.trim().chars() {
        if escaped {
            push(&mut pairs, c);
            escaped = false;
        } else if c == '\\' {
            escaped = true;
        } else if let Some(close) = closing {
            if c == close {
                closing = None;
            } else {
                push(&mut pairs, c);
            }
        } else if let Some(close) = closing_delimiter(c) {
            closing = Some(close);
        } else if c.is_whitespace() {
            let current_empty = pairs
                .last()
                .and_then(|p| p.last())
                .is_none_or(|s| s.is_empty());
            if !current_empty {
                pairs.push(vec![String::new()]);
            }
        } else if c == '=' {
            if pairs
                .last()
                .is_some_and(|p| p.len() == 1 && p[0].is_empty())
            {
                pairs.pop();
            }
            match pairs.last_mut() {
                Some(pair) => pair.push(String::new()),
                None => return Err("`=` without a key before it".into()),
            }
        } else {
            push(&mut pairs, c);
        }
    }
    if escaped {
        return Err("the line ends with a lone backslash".into());
    }
    if let Some(close) = closing {
        return Err(format!(
            "a quoted value is not closed (expected a closing {close})"
        ));
    }
    Ok(pairs
        .into_iter()
        .filter(|p| !(p.len() == 1 && p[0].is_empty()))
        .map(|mut segments| {
            let key = segments.remove(0);
            let value = if segments.is_empty() {
                None
            } else {
                Some(segments.join("="))
            };
            KeyValue { key, value }
        })
        .collect())
}

/// The closing delimiter for an opening quote or bracket, as ASE accepts them.
fn closing_delimiter(c: char) -> Option<char> {
    match c {
        '"' => Some('"'),
        '\'' => Some('\''),
        '{' => Some('}'),
        '[' => Some(']'),
        _ => None,
    }
}

/// Words of a value as ASE splits them before typing: on whitespace and commas.
fn value_words(value: &str) -> Vec<&str> {
    value
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|w| !w.is_empty())
        .collect()
}

/// `word` as Python's `int()`/`float()` see it: underscores between digits
/// (`1_000`) are separators, which Rust's parsers do not accept.
fn python_digits(word: &str) -> std::borrow::Cow<'_, str> {
    if !word.contains('_') {
        return word.into();
    }
    let bytes = word.as_bytes();
    let between_digits = bytes.iter().enumerate().all(|(i, &b)| {
        b != b'_'
            || (i > 0
                && bytes[i - 1].is_ascii_digit()
                && bytes.get(i + 1).is_some_and(u8::is_ascii_digit))
    });
    if between_digits {
        word.replace('_', "").into()
    } else {
        word.into()
    }
}

/// An integer as Python's `int()` reads it.
fn python_int(word: &str) -> Option<i64> {
    python_digits(word).parse().ok()
}

/// A real as Python's `float()` reads it.
fn python_float(word: &str) -> Option<f64> {
    python_digits(word).parse().ok()
}

/// ASE's spellings of true and false in the comment line.
fn comment_bool(word: &str) -> Option<bool> {
    match word {
        "T" | "true" | "True" | "TRUE" => Some(true),
        "F" | "false" | "False" | "FALSE" => Some(false),
        _ => None,
    }
}

/// Type a comment-line value as ASE does: integers, reals, booleans, `_JSON`, string.
fn classify_value(key: &str, value: &str) -> InfoValue {
    if key.eq_ignore_ascii_case("uid") {
        return InfoValue::Str(value.to_string());
    }
    let words = value_words(value);
    if let Some(ints) = words
        .iter()
        .map(|w| python_int(w))
        .collect::<Option<Vec<_>>>()
    {
        return match ints.as_slice() {
            [single] => InfoValue::Int(*single),
            _ => InfoValue::IntArray(ints),
        };
    }
    if let Some(reals) = words
        .iter()
        .map(|w| python_float(w))
        .collect::<Option<Vec<_>>>()
    {
        return match reals.as_slice() {
            [single] => InfoValue::Real(*single),
            _ => InfoValue::RealArray(reals),
        };
    }
    if let Some(bools) = words
        .iter()
        .map(|w| comment_bool(w))
        .collect::<Option<Vec<_>>>()
    {
        return match bools.as_slice() {
            [single] => InfoValue::Bool(*single),
            _ => InfoValue::BoolArray(bools),
        };
    }
    if let Some(json) = value.strip_prefix("_JSON ")
        && let Some(decoded) = decode_json(json)
    {
        return decoded;
    }
    InfoValue::Str(value.to_string())
}

/// A `_JSON` value that maps onto an [`InfoValue`]: a string, a number, a
/// boolean or a flat list of one kind. Anything else stays a string (with its
/// `_JSON ` prefix, so it is written back unchanged).
fn decode_json(json: &str) -> Option<InfoValue> {
    use serde_json::Value;
    // Python's json writes and reads NaN and ±Infinity, serde_json does not:
    // flat lists and scalars are decoded by hand.
    let trimmed = json.trim();
    if let Some(inner) = trimmed.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
        if !inner.contains(['[', ']', '{', '}', '"']) {
            return decode_flat_json_list(inner);
        }
    } else if let Some(InfoValue::Real(x)) = json_number(trimmed) {
        return Some(InfoValue::Real(x));
    }
    let value: Value = serde_json::from_str(json).ok()?;
    let number = |v: &Value| -> Option<InfoValue> {
        match v {
            Value::Number(n) => match n.as_i64() {
                Some(i) => Some(InfoValue::Int(i)),
                None => n.as_f64().map(InfoValue::Real),
            },
            _ => None,
        }
    };
    match &value {
        Value::String(s) => Some(InfoValue::Str(s.clone())),
        Value::Bool(b) => Some(InfoValue::Bool(*b)),
        Value::Number(_) => number(&value),
        Value::Array(items) => {
            if items.is_empty() {
                // numpy makes an empty float array of `[]`.
                return Some(InfoValue::RealArray(Vec::new()));
            }
            if let Some(bools) = items.iter().map(Value::as_bool).collect::<Option<Vec<_>>>() {
                return Some(InfoValue::BoolArray(bools));
            }
            if let Some(ints) = items.iter().map(Value::as_i64).collect::<Option<Vec<_>>>() {
                return Some(InfoValue::IntArray(ints));
            }
            if items.iter().all(Value::is_number) {
                let reals = items
                    .iter()
                    .map(Value::as_f64)
                    .collect::<Option<Vec<_>>>()?;
                return Some(InfoValue::RealArray(reals));
            }
            None
        }
        _ => None,
    }
}

/// A JSON number (Python's spelling, with NaN and ±Infinity) as an Int or Real.
fn json_number(word: &str) -> Option<InfoValue> {
    match word {
        "NaN" => return Some(InfoValue::Real(f64::NAN)),
        "Infinity" => return Some(InfoValue::Real(f64::INFINITY)),
        "-Infinity" => return Some(InfoValue::Real(f64::NEG_INFINITY)),
        _ => {}
    }
    let numeric = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_digit() || matches!(c, '-' | '+' | '.' | 'e' | 'E'))
        && word
            .chars()
            .next()
            .is_some_and(|c| c == '-' || c.is_ascii_digit());
    if !numeric {
        return None;
    }
    if let Ok(i) = word.parse::<i64>() {
        return Some(InfoValue::Int(i));
    }
    word.parse::<f64>().ok().map(InfoValue::Real)
}

/// The items of a JSON list without strings or nesting, as one typed array.
fn decode_flat_json_list(inner: &str) -> Option<InfoValue> {
    if inner.trim().is_empty() {
        // numpy makes an empty float array of `[]`.
        return Some(InfoValue::RealArray(Vec::new()));
    }
    let items: Vec<&str> = inner.split(',').map(str::trim).collect();
    let bools: Option<Vec<bool>> = items
        .iter()
        .map(|item| match *item {
            "true" => Some(true),
            "false" => Some(false),
            _ => None,
        })
        .collect();
    if let Some(bools) = bools {
        return Some(InfoValue::BoolArray(bools));
    }
    let numbers: Vec<InfoValue> = items
        .iter()
        .map(|item| json_number(item))
        .collect::<Option<_>>()?;
    let ints: Option<Vec<i64>> = numbers
        .iter()
        .map(|n| match n {
            InfoValue::Int(i) => Some(*i),
            _ => None,
        })
        .collect();
    if let Some(ints) = ints {
        return Some(InfoValue::IntArray(ints));
    }
    let reals = numbers
        .iter()
        .map(|n| match n {
            InfoValue::Int(i) => *i as f64,
            InfoValue::Real(x) => *x,
            _ => f64::NAN,
        })
        .collect();
    Some(InfoValue::RealArray(reals))
}

// ------------------------------------------------------------------ properties

/// The type letter of a per-atom column.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Real,
    Int,
    Str,
    Logical,
}

/// One `name:type:columns` entry of `Properties`.
struct Property {
    name: String,
    kind: Kind,
    columns: usize,
}

/// Parse `species:S:1:pos:R:3:…` into its entries, checking the special names.
fn parse_properties(spec: &str) -> Result<Vec<Property>, String> {
    let fields: Vec<&str> = spec.split(':').collect();
    if !fields.len().is_multiple_of(3) {
        return Err(format!(
            "Properties=`{}` is not a list of name:type:columns triplets",
            shorten(spec)
        ));
    }
    let mut properties: Vec<Property> = Vec::new();
    for triplet in fields.chunks(3) {
        let name = triplet[0];
        let kind = match triplet[1] {
            "R" => Kind::Real,
            "I" => Kind::Int,
            "S" => Kind::Str,
            "L" => Kind::Logical,
            other => {
                return Err(format!(
                    "Properties: `{name}` has type `{other}`, expected R, I, S or L"
                ));
            }
        };
        let columns: usize = match triplet[2].parse() {
            Ok(n) if n > 0 => n,
            _ => {
                return Err(format!(
                    "Properties: `{name}` has column count `{}`, expected a positive integer",
                    triplet[2]
                ));
            }
        };
        if let Some(problem) = column_name_problem(name) {
            return Err(format!("Properties: the column name {name:?} {problem}"));
        }
        if properties.iter().any(|p| p.name == name) {
            return Err(format!("Properties: `{name}` appears twice"));
        }
        if let Some(meant) = match name {
            "symbols" => Some("species"),
            "positions" => Some("pos"),
            "numbers" => Some("Z"),
            _ => None,
        } {
            return Err(format!(
                "Properties: `{name}` is ambiguous (ASE reads it in place of `{meant}`); name the column `{meant}`"
            ));
        }
        let expected = match name {
            "species" => Some((Kind::Str, "S:1")),
            "pos" => Some((Kind::Real, "R:3")),
            "Z" | "tags" => Some((Kind::Int, "I:1")),
            "move_mask" => Some((Kind::Logical, "L:1 or L:3")),
            _ => None,
        };
        if let Some((expected_kind, text)) = expected {
            let columns_ok = match name {
                "pos" => columns == 3,
                "move_mask" => columns == 1 || columns == 3,
                _ => columns == 1,
            };
            if kind != expected_kind || !columns_ok {
                return Err(format!(
                    "Properties: `{name}` is {}:{columns}, expected {text}",
                    triplet[1]
                ));
            }
        }
        properties.push(Property {
            name: name.to_string(),
            kind,
            columns,
        });
    }
    if !properties
        .iter()
        .any(|p| p.name == "species" || p.name == "Z")
    {
        return Err(
            "Properties has neither `species` nor `Z`: the atoms' elements are unknown".into(),
        );
    }
    if !properties.iter().any(|p| p.name == "pos") {
        return Err("Properties has no `pos:R:3`: the atoms' positions are unknown".into());
    }
    Ok(properties)
}

/// The element of a species word: a symbol in any case (`C`, `ag`) or an atomic number.
fn parse_species(word: &str) -> Option<u8> {
    if let Ok(number) = word.parse::<u8>() {
        return elements::by_number(number).map(|e| e.number);
    }
    let mut chars = word.chars();
    let first = chars.next()?;
    let symbol: String = first
        .to_uppercase()
        .chain(chars.flat_map(char::to_lowercase))
        .collect();
    elements::by_symbol(&symbol).map(|e| e.number)
}

/// Per-atom logical values as ASE's parser accepts them.
fn parse_logical(word: &str) -> Option<bool> {
    match word {
        "T" | "True" => Some(true),
        "F" | "False" => Some(false),
        _ => None,
    }
}

/// Columns being filled for one property while reading atom lines.
enum ColumnData {
    Real(Vec<f64>),
    Int(Vec<i64>),
    Str(Vec<String>),
    Logical(Vec<bool>),
}

// ----------------------------------------------------------------------- frame

/// Build one structure from its comment line and atom lines (`comment_index`
/// is the 0-based index of the comment line in the file).
fn parse_frame(
    context: &Context,
    comment: &str,
    comment_index: usize,
    atom_lines: &[&str],
) -> Result<Structure, ReadError> {
    let comment_line = comment_index + 1;
    let header = parse_comment(context, comment, comment_line)?;
    let cell = header.cell(context, comment_line)?;
    let pbc = header.pbc(context, comment_line)?;
    let (properties, strict) = header.properties(context, comment_line)?;
    let columns = read_columns(context, comment_line, &properties, strict, atom_lines)?;
    let PerAtomColumns {
        numbers,
        positions,
        fixed,
        tags,
        arrays,
    } = assemble_columns(context, comment_line, &properties, columns)?;
    let structure = Structure {
        numbers,
        positions,
        cell,
        pbc,
        fixed,
        tags,
        info: header.info,
        arrays,
    };
    structure
        .validate()
        .map_err(|error| context.error(comment_line, error.to_string()))?;
    Ok(structure)
}

/// The comment line of a frame: its info pairs and the three keys that
/// describe the frame itself, still untyped.
struct Header {
    info: BTreeMap<String, InfoValue>,
    lattice: Option<InfoValue>,
    pbc: Option<InfoValue>,
    properties: Option<InfoValue>,
}

/// Split a comment line into key=value pairs (or a plain comment).
fn parse_comment(
    context: &Context,
    comment: &str,
    comment_line: usize,
) -> Result<Header, ReadError> {
    let mut info: BTreeMap<String, InfoValue> = BTreeMap::new();
    let mut lattice: Option<InfoValue> = None;
    let mut pbc_value: Option<InfoValue> = None;
    let mut properties_value: Option<InfoValue> = None;
    if comment.contains('=') {
        let pairs =
            split_key_values(comment).map_err(|message| context.error(comment_line, message))?;
        for KeyValue { key, value } in pairs {
            if key.is_empty() {
                return Err(context.error(comment_line, "a key=value pair has an empty key"));
            }
            // A bare key means `T`, which ASE leaves a string for `uid`.
            let typed = classify_value(&key, value.as_deref().unwrap_or("T"));
            match key.as_str() {
                "Lattice" => lattice = Some(typed),
                "pbc" => pbc_value = Some(typed),
                "Properties" => properties_value = Some(typed),
                _ => {
                    info.insert(key, typed);
                }
            }
        }
    } else if !comment.trim().is_empty() {
        info.insert("comment".into(), InfoValue::Str(comment.trim().to_string()));
    }

    Ok(Header {
        info,
        lattice,
        pbc: pbc_value,
        properties: properties_value,
    })
}

impl Header {
    /// The cell of `Lattice` (none when absent or all zeros, as ASE writes it).
    fn cell(&self, context: &Context, comment_line: usize) -> Result<Option<Cell>, ReadError> {
        Ok(match &self.lattice {
            None => None,
            Some(value) => {
                let numbers: Option<Vec<f64>> = match value {
                    InfoValue::RealArray(v) => Some(v.clone()),
                    InfoValue::IntArray(v) => Some(v.iter().map(|&x| x as f64).collect()),
                    _ => None,
                };
                match numbers {
                    Some(v) if v.len() == 9 && v.iter().all(|x| x.is_finite()) => {
                        if v.iter().all(|&x| x == 0.0) {
                            None
                        } else {
                            Some(Cell::new([
                                [v[0], v[1], v[2]],
                                [v[3], v[4], v[5]],
                                [v[6], v[7], v[8]],
                            ]))
                        }
                    }
                    _ => {
                        return Err(context.error(
                        comment_line,
                        "Lattice must be nine finite numbers in quotes, \"ax ay az bx by bz cx cy cz\" (Å)",
                    ));
                    }
                }
            }
        })
    }

    /// Periodicity per axis: `pbc`, or periodic along all axes when a `Lattice` is given.
    fn pbc(&self, context: &Context, comment_line: usize) -> Result<[bool; 3], ReadError> {
        Ok(match &self.pbc {
            None => [self.lattice.is_some(); 3],
            Some(InfoValue::Bool(b)) => [*b; 3],
            Some(InfoValue::BoolArray(v)) if v.len() == 3 => [v[0], v[1], v[2]],
            Some(InfoValue::IntArray(v)) if v.len() == 3 => [v[0] != 0, v[1] != 0, v[2] != 0],
            Some(_) => {
                return Err(context.error(
                    comment_line,
                    "pbc must be three logicals in quotes, e.g. pbc=\"T T F\"",
                ));
            }
        })
    }

    /// The column layout and whether it was given (strict) or is plain XYZ's
    /// `species pos` with extra columns ignored.
    fn properties(
        &self,
        context: &Context,
        comment_line: usize,
    ) -> Result<(Vec<Property>, bool), ReadError> {
        Ok(match &self.properties {
            None => (
                parse_properties("species:S:1:pos:R:3")
                    .map_err(|m| context.error(comment_line, m))?,
                false,
            ),
            Some(InfoValue::Str(spec)) => (
                parse_properties(spec).map_err(|m| context.error(comment_line, m))?,
                true,
            ),
            Some(_) => {
                return Err(context.error(
                comment_line,
                "Properties must be name:type:columns triplets, e.g. Properties=species:S:1:pos:R:3",
            ));
            }
        })
    }
}

/// The parsed columns of every atom line, in `Properties` order, with the
/// atomic numbers of a `species` column.
struct Columns {
    atoms: usize,
    data: Vec<ColumnData>,
    numbers_from_species: Vec<u8>,
}

/// Read the atom lines column by column, checking each word against its property's type.
fn read_columns(
    context: &Context,
    comment_line: usize,
    properties: &[Property],
    strict: bool,
    atom_lines: &[&str],
) -> Result<Columns, ReadError> {
    let total_columns: usize = properties.iter().map(|p| p.columns).sum();

    let n = atom_lines.len();
    let mut data: Vec<ColumnData> = properties
        .iter()
        .map(|p| {
            let capacity = n * p.columns;
            match p.kind {
                Kind::Real => ColumnData::Real(Vec::with_capacity(capacity)),
                Kind::Int => ColumnData::Int(Vec::with_capacity(capacity)),
                Kind::Str => ColumnData::Str(Vec::with_capacity(capacity)),
                Kind::Logical => ColumnData::Logical(Vec::with_capacity(capacity)),
            }
        })
        .collect();
    let mut numbers_from_species: Vec<u8> = Vec::with_capacity(n);
    for (atom, text) in atom_lines.iter().enumerate() {
        let line = comment_line + 1 + atom;
        let words: Vec<&str> = text.split_whitespace().collect();
        let enough = if strict {
            words.len() == total_columns
        } else {
            words.len() >= total_columns
        };
        if !enough {
            let spec: Vec<String> = properties
                .iter()
                .map(|p| format!("{}:{}", p.name, p.columns))
                .collect();
            return Err(context.error(
                line,
                format!(
                    "atom {} has {} columns but {} expects {total_columns} ({})",
                    atom + 1,
                    words.len(),
                    if strict {
                        "Properties"
                    } else {
                        "plain XYZ (symbol x y z)"
                    },
                    spec.join(" ")
                ),
            ));
        }
        let mut column = 0;
        for (property, store) in properties.iter().zip(data.iter_mut()) {
            for _ in 0..property.columns {
                let word = words[column];
                column += 1;
                let bad = |what: &str| {
                    context.error(
                        line,
                        format!(
                            "column {column} (`{}`) of atom {}: expected {what}, found `{}`",
                            property.name,
                            atom + 1,
                            shorten(word)
                        ),
                    )
                };
                match store {
                    ColumnData::Real(values) => {
                        let x = python_float(word).ok_or_else(|| bad("a real number"))?;
                        if property.name == "pos" && !x.is_finite() {
                            return Err(bad("a finite coordinate in Å"));
                        }
                        values.push(x);
                    }
                    ColumnData::Int(values) => {
                        let x = python_int(word).ok_or_else(|| bad("an integer"))?;
                        values.push(x);
                    }
                    ColumnData::Logical(values) => {
                        values.push(parse_logical(word).ok_or_else(|| bad("T or F"))?);
                    }
                    ColumnData::Str(values) => {
                        if property.name == "species" {
                            let z = parse_species(word).ok_or_else(|| {
                                bad("a chemical symbol (H to Cm) or an atomic number")
                            })?;
                            numbers_from_species.push(z);
                        } else {
                            values.push(word.to_string());
                        }
                    }
                }
            }
        }
    }

    Ok(Columns {
        atoms: n,
        data,
        numbers_from_species,
    })
}

/// The per-atom fields of a structure, built from its columns.
struct PerAtomColumns {
    numbers: Vec<u8>,
    positions: Vec<[f64; 3]>,
    fixed: Vec<bool>,
    tags: Vec<i32>,
    arrays: BTreeMap<String, PerAtom>,
}

/// Turn the columns into the structure's fields: `pos`, `Z` (over
/// `species`, as in ASE), `tags` and `move_mask` are typed fields, the rest
/// per-atom arrays.
fn assemble_columns(
    context: &Context,
    comment_line: usize,
    properties: &[Property],
    columns: Columns,
) -> Result<PerAtomColumns, ReadError> {
    let Columns {
        atoms: n,
        data,
        numbers_from_species,
    } = columns;
    let mut numbers = numbers_from_species;
    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut fixed = vec![false; n];
    let mut tags = vec![0i32; n];
    let mut arrays = BTreeMap::new();
    for (property, store) in properties.iter().zip(data) {
        match (property.name.as_str(), store) {
            ("species", _) => {}
            ("pos", ColumnData::Real(values)) => {
                positions = values.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            }
            ("Z", ColumnData::Int(values)) => {
                // Z takes precedence over species, as in ASE.
                let mut from_z = Vec::with_capacity(n);
                for (atom, &z) in values.iter().enumerate() {
                    let known = u8::try_from(z).ok().and_then(elements::by_number);
                    match known {
                        Some(element) => from_z.push(element.number),
                        None => {
                            return Err(context.error(
                                comment_line + 1 + atom,
                                format!(
                                    "atom {}: atomic number {z} is not an element curvhop knows (1 to 96)",
                                    atom + 1
                                ),
                            ));
                        }
                    }
                }
                numbers = from_z;
            }
            ("tags", ColumnData::Int(values)) => {
                for (atom, &tag) in values.iter().enumerate() {
                    tags[atom] = i32::try_from(tag).map_err(|_| {
                        context.error(
                            comment_line + 1 + atom,
                            format!("atom {}: tag {tag} does not fit in 32 bits", atom + 1),
                        )
                    })?;
                }
            }
            ("move_mask", ColumnData::Logical(values)) => {
                let columns = property.columns;
                for (atom, mask) in values.chunks(columns).enumerate() {
                    if mask.iter().all(|&m| m) {
                        fixed[atom] = false;
                    } else if mask.iter().all(|&m| !m) {
                        fixed[atom] = true;
                    } else {
                        return Err(context.error(
                            comment_line + 1 + atom,
                            format!(
                                "atom {}: move_mask fixes only some directions (ASE's FixCartesian), which curvhop does not support",
                                atom + 1
                            ),
                        ));
                    }
                }
            }
            (name, store) => {
                let columns = property.columns;
                let array = match store {
                    ColumnData::Real(values) => PerAtom::Real { columns, values },
                    ColumnData::Int(values) => PerAtom::Int { columns, values },
                    ColumnData::Str(values) => PerAtom::Str { columns, values },
                    ColumnData::Logical(values) => PerAtom::Bool { columns, values },
                };
                arrays.insert(name.to_string(), array);
            }
        }
    }
    Ok(PerAtomColumns {
        numbers,
        positions,
        fixed,
        tags,
        arrays,
    })
}

// ---------------------------------------------------------------------- writer

/// Write `frames` as extended XYZ to `writer`, all or nothing: every frame is
/// checked and formatted before the first byte is written.
///
/// A frame is rejected (`InvalidInput`) when its per-atom arrays do not have
/// one entry per atom, an element is unknown, an array name cannot appear in
/// `Properties` (empty, reserved, or holding a space, `:`, a quote, a bracket
/// or a backslash), a string column holds an empty or space-containing
/// value, or an info key is empty, holds a line break or is one of
/// `Lattice`, `Properties`, `pbc`. Structures read by [`parse`] always pass.
pub fn write_extxyz(writer: &mut impl Write, frames: &[Structure]) -> io::Result<()> {
    let text = try_to_extxyz_string(frames)
        .map_err(|message| io::Error::new(io::ErrorKind::InvalidInput, message))?;
    writer.write_all(text.as_bytes())
}

/// `frames` as extended XYZ text; the same checks as [`write_extxyz`].
pub fn to_extxyz_string(frames: &[Structure]) -> io::Result<String> {
    try_to_extxyz_string(frames)
        .map_err(|message| io::Error::new(io::ErrorKind::InvalidInput, message))
}

/// Write `frames` as extended XYZ to `path` atomically (see [`write_atomic`]).
pub fn write_file_atomic(path: &Path, frames: &[Structure]) -> io::Result<()> {
    let text = try_to_extxyz_string(frames).map_err(|message| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("cannot write {}: {message}", path.display()),
        )
    })?;
    write_atomic(path, text.as_bytes())
}

/// Replace the file at `path` by `bytes` so that it is never seen half-written:
/// write a temporary file in the same directory, flush it to disk, rename it
/// over `path`, then flush the directory entry.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    replace_file(path, bytes)?;
    // Persist the rename itself; some file systems cannot sync a directory,
    // and the data is already safe under its new name, so failure is ignored.
    let directory = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    if let Ok(dir) = std::fs::File::open(directory) {
        let _ = dir.sync_all();
    }
    Ok(())
}

/// [`write_atomic`] without flushing the directory entry: never seen
/// half-written either, but after a power failure the old file may be back
/// until the directory is synced, e.g. by a later [`write_atomic`] in it
/// (one sync for several files).
pub fn replace_file(path: &Path, bytes: &[u8]) -> io::Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let with_path = |error: io::Error| {
        io::Error::new(
            error.kind(),
            format!("cannot write {}: {error}", path.display()),
        )
    };
    let name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("cannot write {}: the path has no file name", path.display()),
        )
    })?;
    let directory = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut attempt = 0;
    let (temporary, mut file) = loop {
        let counter = COUNTER.fetch_add(1, Ordering::Relaxed);
        let candidate = directory.join(format!(
            ".{}.{}.{counter}.tmp",
            name.to_string_lossy(),
            std::process::id()
        ));
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&candidate)
        {
            Ok(file) => break (candidate, file),
            Err(error) if error.kind() == io::ErrorKind::AlreadyExists && attempt < 100 => {
                attempt += 1;
            }
            Err(error) => return Err(with_path(error)),
        }
    };
    let written = file
        .write_all(bytes)
        .and_then(|()| file.sync_all())
        .and_then(|()| {
            drop(file);
            std::fs::rename(&temporary, path)
        });
    if let Err(error) = written {
        // Best effort: the temporary file is ours and useless now.
        let _ = std::fs::remove_file(&temporary);
        return Err(with_path(error));
    }
    Ok(())
}

/// Names that `Properties` gives a meaning of its own, including ASE's
/// internal names, which its reader takes in place of species, pos and Z.
const RESERVED_COLUMNS: [&str; 8] = [
    "species",
    "pos",
    "Z",
    "move_mask",
    "tags",
    "symbols",
    "positions",
    "numbers",
];

/// `frames` as extended XYZ, or why one cannot be written.
fn try_to_extxyz_string(frames: &[Structure]) -> Result<String, String> {
    let mut text = String::new();
    for (index, frame) in frames.iter().enumerate() {
        check_writable(frame).map_err(|message| format!("frame {}: {message}", index + 1))?;
        write_frame(&mut text, frame);
    }
    Ok(text)
}

/// Reasons `structure` cannot be written so that it reads back the same.
fn check_writable(structure: &Structure) -> Result<(), String> {
    let n = structure.len();
    let lengths = [
        ("positions", structure.positions.len()),
        ("fixed", structure.fixed.len()),
        ("tags", structure.tags.len()),
    ];
    for (name, found) in lengths {
        if found != n {
            return Err(format!("`{name}` has {found} entries for {n} atoms"));
        }
    }
    for (index, &number) in structure.numbers.iter().enumerate() {
        if elements::by_number(number).is_none() {
            return Err(format!("atom {index} has unknown atomic number {number}"));
        }
    }
    for (name, array) in &structure.arrays {
        if RESERVED_COLUMNS.contains(&name.as_str()) {
            return Err(format!(
                "per-atom array `{name}` has a name Properties reserves ({})",
                RESERVED_COLUMNS.join(", ")
            ));
        }
        if let Some(problem) = column_name_problem(name) {
            return Err(format!("per-atom array name {name:?} {problem}"));
        }
        if array.columns() == 0 || array.atoms() != n || array_len(array) != n * array.columns() {
            return Err(format!(
                "per-atom array `{name}` does not hold {} values per atom for {n} atoms",
                array.columns()
            ));
        }
        if let PerAtom::Str { values, .. } = array
            && let Some(bad) = values
                .iter()
                .find(|v| v.is_empty() || v.chars().any(char::is_whitespace))
        {
            return Err(format!(
                "per-atom array `{name}` holds `{bad}`: string columns need non-empty values without spaces"
            ));
        }
    }
    let mut empty_uids = 0;
    for (key, value) in &structure.info {
        if key.is_empty() || matches!(key.as_str(), "Lattice" | "Properties" | "pbc") {
            return Err(format!(
                "info key `{key}` is empty or reserved (Lattice, Properties and pbc are written from the structure itself)"
            ));
        }
        // A line break cannot be quoted; ASE never types `uid`, so its value
        // cannot go through JSON either.
        let uid_breaks = key.eq_ignore_ascii_case("uid")
            && matches!(value, InfoValue::Str(uid) if uid.contains('\n'));
        if key.contains('\n') || uid_breaks {
            return Err(format!("info `{key:?}` holds a line break"));
        }
        if key.eq_ignore_ascii_case("uid") && matches!(value, InfoValue::Str(v) if v.is_empty()) {
            empty_uids += 1;
            if empty_uids > 1 {
                return Err(
                    "more than one empty `uid` in info: only one empty value can be written".into(),
                );
            }
        }
        if key.eq_ignore_ascii_case("uid") && !matches!(value, InfoValue::Str(_)) {
            return Err(format!(
                "info `{key}` must be a string: ASE reads it as one whatever it holds"
            ));
        }
    }
    Ok(())
}

/// Why `name` cannot be a column name in an unquoted `Properties` value, if it cannot.
fn column_name_problem(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        Some("is empty")
    } else if name.chars().any(|c| {
        c.is_whitespace()
            || c.is_control()
            || matches!(c, ':' | '"' | '\'' | '{' | '}' | '[' | ']' | '\\')
    }) {
        Some("holds a space, a colon, a quote, a bracket or a backslash")
    } else {
        None
    }
}

/// Total number of values in a per-atom array.
fn array_len(array: &PerAtom) -> usize {
    match array {
        PerAtom::Real { values, .. } => values.len(),
        PerAtom::Int { values, .. } => values.len(),
        PerAtom::Bool { values, .. } => values.len(),
        PerAtom::Str { values, .. } => values.len(),
    }
}

/// Append one checked frame to `text`.
fn write_frame(text: &mut String, s: &Structure) {
    let n = s.len();
    let any_fixed = s.fixed.iter().any(|&f| f);
    let any_tag = s.tags.iter().any(|&t| t != 0);

    let mut comment: Vec<String> = Vec::new();
    if let Some(cell) = &s.cell
        && cell.vectors().iter().flatten().any(|&x| x != 0.0)
    {
        let numbers: Vec<String> = cell
            .vectors()
            .iter()
            .flatten()
            .map(|&x| python_repr(x))
            .collect();
        comment.push(format!("Lattice=\"{}\"", numbers.join(" ")));
    }
    let mut spec = String::from("species:S:1:pos:R:3");
    if any_fixed {
        spec.push_str(":move_mask:L:1");
    }
    if any_tag {
        spec.push_str(":tags:I:1");
    }
    for (name, array) in &s.arrays {
        let letter = match array {
            PerAtom::Real { .. } => 'R',
            PerAtom::Int { .. } => 'I',
            PerAtom::Bool { .. } => 'L',
            PerAtom::Str { .. } => 'S',
        };
        let _ = write!(spec, ":{name}:{letter}:{}", array.columns());
    }
    comment.push(format!("Properties={spec}"));
    // An empty value must come last (see `split_key_values`); only `uid`
    // can have one, other empty strings are written as JSON.
    let mut last = None;
    for (key, value) in &s.info {
        let pair = format!("{}={}", quote_if_needed(key, true), info_text(key, value));
        if matches!(value, InfoValue::Str(v) if v.is_empty()) && key.eq_ignore_ascii_case("uid") {
            last = Some(pair);
        } else {
            comment.push(pair);
        }
    }
    let flags: Vec<&str> = s.pbc.iter().map(|&p| if p { "T" } else { "F" }).collect();
    comment.push(format!("pbc=\"{}\"", flags.join(" ")));
    comment.extend(last);

    let _ = writeln!(text, "{n}");
    let _ = writeln!(text, "{}", comment.join(" "));
    for i in 0..n {
        let _ = write!(text, "{:<2}", s.element(i).symbol);
        for &x in &s.positions[i] {
            text.push(' ');
            write_column_real(text, x);
        }
        if any_fixed {
            text.push(' ');
            text.push_str(column_bool(!s.fixed[i]));
        }
        if any_tag {
            let _ = write!(text, " {:>8}", s.tags[i]);
        }
        for array in s.arrays.values() {
            let columns = array.columns();
            let range = i * columns..(i + 1) * columns;
            match array {
                PerAtom::Real { values, .. } => {
                    for &x in &values[range] {
                        text.push(' ');
                        write_column_real(text, x);
                    }
                }
                PerAtom::Int { values, .. } => {
                    for x in &values[range] {
                        let _ = write!(text, " {x:>8}");
                    }
                }
                PerAtom::Bool { values, .. } => {
                    for &b in &values[range] {
                        text.push(' ');
                        text.push_str(column_bool(b));
                    }
                }
                PerAtom::Str { values, .. } => {
                    for v in &values[range] {
                        let _ = write!(text, " {v:<2}");
                    }
                }
            }
        }
        text.push('\n');
    }
}

/// A real column as ASE's `%16.8f`, or in full when eight decimals would
/// not read back exactly, appended to `text`.
fn write_column_real(text: &mut String, x: f64) {
    let digits = ShortestDigits::of(x);
    let fixed = match &digits {
        // Below 1e7 half an ulp is under 1e-9, so eight decimals read back
        // exactly just when the shortest digits end by the eighth decimal
        // (and then they are those digits): no parse needed.
        Some(d) if x.abs() < 1e7 => d.fraction_digits() <= 8,
        Some(_) if x.abs() < 1e8 => format!("{x:.8}")
            .parse::<f64>()
            .is_ok_and(|y| y.to_bits() == x.to_bits()),
        _ => false,
    };
    if fixed {
        let _ = write!(text, "{x:>16.8}");
        return;
    }
    let start = text.len();
    write_python_repr(text, x, digits.as_ref());
    // Right-aligned in 16 columns, as `%16s`, without a padding string per value.
    const SIXTEEN_SPACES: &str = "                ";
    let width = text.len() - start;
    if let Some(padding) = SIXTEEN_SPACES.get(width..) {
        text.insert_str(start, padding);
    }
}

/// A logical column as ASE's `' %.1s'`.
fn column_bool(b: bool) -> &'static str {
    if b { " T" } else { " F" }
}

/// The shortest digits that read back to a finite number, as `{:e}` gives
/// them: `-1.2345e-5` is sign `-`, digits `12345`, exponent −5.
struct ShortestDigits {
    negative: bool,
    /// ASCII digits, the first nonzero unless the number is zero.
    digits: [u8; 24],
    len: usize,
    /// Decimal exponent of the first digit.
    exponent: i32,
}

impl ShortestDigits {
    /// The digits of `x`; `None` for NaN and infinities.
    fn of(x: f64) -> Option<Self> {
        if !x.is_finite() {
            return None;
        }
        let mut buffer = [0u8; 32];
        let mut cursor = io::Cursor::new(&mut buffer[..]);
        // Shortest round-trip digits: at most 17, with sign, dot and
        // exponent within the buffer.
        write!(cursor, "{x:e}").ok()?;
        let written = cursor.position() as usize;
        let text = std::str::from_utf8(&buffer[..written]).ok()?;
        let (mantissa, exponent) = text.split_once('e')?;
        let (negative, mantissa) = match mantissa.strip_prefix('-') {
            Some(rest) => (true, rest),
            None => (false, mantissa),
        };
        let mut digits = [0u8; 24];
        let mut len = 0;
        for byte in mantissa.bytes().filter(|b| b.is_ascii_digit()) {
            *digits.get_mut(len)? = byte;
            len += 1;
        }
        Some(Self {
            negative,
            digits,
            len,
            exponent: exponent.parse().ok()?,
        })
    }

    /// The digits as text.
    fn text(&self) -> &str {
        // Only ASCII digits are stored.
        std::str::from_utf8(&self.digits[..self.len]).unwrap_or("0")
    }

    /// How many digits come after the decimal point in positional notation.
    fn fraction_digits(&self) -> i64 {
        (self.len as i64 - 1 - i64::from(self.exponent)).max(0)
    }
}

/// `x` as Python's `repr(float)`: the shortest digits that read back to `x`,
/// positional for exponents −4 to 15 and `1e-05`-style otherwise.
pub(crate) fn python_repr(x: f64) -> String {
    let mut text = String::with_capacity(24);
    write_python_repr(&mut text, x, ShortestDigits::of(x).as_ref());
    text
}

/// [`python_repr`] appended to `text`, from `x`'s digits (`None`: not finite).
fn write_python_repr(text: &mut String, x: f64, digits: Option<&ShortestDigits>) {
    let Some(d) = digits else {
        text.push_str(if x.is_nan() {
            "nan"
        } else if x > 0.0 {
            "inf"
        } else {
            "-inf"
        });
        return;
    };
    if d.negative {
        text.push('-');
    }
    let (all, exponent) = (d.text(), d.exponent);
    if (-4..16).contains(&exponent) {
        if exponent >= 0 {
            let integer_digits = exponent as usize + 1;
            if all.len() <= integer_digits {
                text.push_str(all);
                text.extend(std::iter::repeat_n('0', integer_digits - all.len()));
                text.push_str(".0");
            } else {
                let (integer, fraction) = all.split_at(integer_digits);
                let _ = write!(text, "{integer}.{fraction}");
            }
        } else {
            text.push_str("0.");
            text.extend(std::iter::repeat_n('0', (-exponent - 1) as usize));
            text.push_str(all);
        }
    } else {
        let (first, rest) = all.split_at(1);
        text.push_str(first);
        if !rest.is_empty() {
            text.push('.');
            text.push_str(rest);
        }
        let exponent_sign = if exponent < 0 { '-' } else { '+' };
        let _ = write!(text, "e{exponent_sign}{:02}", exponent.abs());
    }
}

/// An info value as it appears after `key=`.
fn info_text(key: &str, value: &InfoValue) -> String {
    let flag = |b: bool| if b { "T" } else { "F" };
    match value {
        InfoValue::Bool(b) => flag(*b).into(),
        InfoValue::Int(i) => i.to_string(),
        InfoValue::Real(x) => python_repr(*x),
        InfoValue::Str(s) if key.eq_ignore_ascii_case("uid") => quote_if_needed(s, false),
        InfoValue::Str(s) => {
            // Strings that ASE would read as something else (a number, T/F,
            // a list, nothing) or that span lines go through JSON.
            let reads_back = !s.is_empty()
                && !s.chars().any(char::is_control)
                && classify_value(key, s) == InfoValue::Str(s.clone());
            if reads_back {
                quote_if_needed(s, false)
            } else {
                quote_if_needed(&format!("_JSON {}", json_string(s)), false)
            }
        }
        InfoValue::BoolArray(v) => list_text(v.iter().map(|&b| flag(b).to_string()), |b| {
            if b == "T" {
                "true".into()
            } else {
                "false".into()
            }
        }),
        InfoValue::IntArray(v) => list_text(v.iter().map(i64::to_string), |s| s.to_string()),
        InfoValue::RealArray(v) => list_text(v.iter().map(|&x| python_repr(x)), json_real),
    }
}

/// A list as ASE writes it (`"1 2 3"`); lists of fewer than two items would
/// read back as a scalar, so they are written as `_JSON [...]`, which ASE
/// reads as a list.
fn list_text(items: impl Iterator<Item = String>, json_item: impl Fn(&str) -> String) -> String {
    let items: Vec<String> = items.collect();
    if items.len() >= 2 {
        quote_if_needed(&items.join(" "), false)
    } else {
        let json: Vec<String> = items.iter().map(|i| json_item(i)).collect();
        quote_if_needed(&format!("_JSON [{}]", json.join(", ")), false)
    }
}

/// A real in Python-repr spelling as JSON (which spells the non-finite values differently).
fn json_real(repr: &str) -> String {
    match repr {
        "nan" => "NaN".into(),
        "inf" => "Infinity".into(),
        "-inf" => "-Infinity".into(),
        other => other.into(),
    }
}

/// `s` as a JSON string literal.
fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() => {
                let mut buffer = [0u16; 2];
                for unit in c.encode_utf16(&mut buffer) {
                    let _ = write!(out, "\\u{unit:04x}");
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// `s` quoted as ASE's `escape` does (when it holds spaces, quotes or
/// brackets), plus backslashes escaped so that they survive reading; keys
/// are also quoted when they hold `=`, values when they end with one (ASE's
/// reader would take the next key as part of the value).
fn quote_if_needed(s: &str, is_key: bool) -> String {
    let needs_quotes = s.is_empty()
        || s.ends_with('=')
        || s.chars().any(|c| {
            c.is_whitespace()
                || matches!(c, '"' | '\'' | '{' | '}' | '[' | ']')
                || (is_key && c == '=')
        });
    let mut escaped = String::with_capacity(s.len() + 2);
    for c in s.chars() {
        if c == '\\' || (needs_quotes && c == '"') {
            escaped.push('\\');
        }
        escaped.push(c);
    }
    if needs_quotes {
        format!("\"{escaped}\"")
    } else {
        escaped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The column as it was first written: `%.8f` parsed back to test it.
    fn reference_column_real(x: f64) -> String {
        if x.is_finite() && x.abs() < 1e8 {
            let fixed = format!("{x:.8}");
            if fixed
                .parse::<f64>()
                .is_ok_and(|y| y.to_bits() == x.to_bits())
            {
                return format!("{fixed:>16}");
            }
        }
        format!("{:>16}", reference_python_repr(x))
    }

    /// Python's repr as first written, from `{:e}` by string operations.
    fn reference_python_repr(x: f64) -> String {
        if x.is_nan() {
            return "nan".into();
        }
        if x.is_infinite() {
            return if x > 0.0 { "inf".into() } else { "-inf".into() };
        }
        // `{:e}` gives the shortest round-trip digits as d.ddde±x.
        let scientific = format!("{x:e}");
        let (mantissa, exponent) = scientific.split_once('e').unwrap_or((&scientific, "0"));
        let exponent: i32 = exponent.parse().unwrap_or(0);
        let (sign, mantissa) = match mantissa.strip_prefix('-') {
            Some(rest) => ("-", rest),
            None => ("", mantissa),
        };
        let digits: String = mantissa.chars().filter(|c| *c != '.').collect();
        if (-4..16).contains(&exponent) {
            if exponent >= 0 {
                let integer_digits = exponent as usize + 1;
                if digits.len() <= integer_digits {
                    let zeros = "0".repeat(integer_digits - digits.len());
                    format!("{sign}{digits}{zeros}.0")
                } else {
                    let (integer, fraction) = digits.split_at(integer_digits);
                    format!("{sign}{integer}.{fraction}")
                }
            } else {
                let zeros = "0".repeat((-exponent - 1) as usize);
                format!("{sign}0.{zeros}{digits}")
            }
        } else {
            let (first, rest) = digits.split_at(1);
            let mantissa = if rest.is_empty() {
                first.to_string()
            } else {
                format!("{first}.{rest}")
            };
            let exponent_sign = if exponent < 0 { '-' } else { '+' };
            format!("{sign}{mantissa}e{exponent_sign}{:02}", exponent.abs())
        }
    }

    /// Doubles of every kind a column meets: positions with few decimals
    /// (read back in eight), full-precision ones, tiny, huge, zeros.
    fn column_values() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>(),
            (-1e9..1e9f64),
            (-100.0..100.0f64),
            ((-1e6..1e6f64), 0..10i32)
                .prop_map(|(x, k)| (x * 10f64.powi(k)).round() / 10f64.powi(k)),
            ((-1e8..1e8f64), 0..9i32)
                .prop_map(|(x, k)| (x * 10f64.powi(k)).round() / 10f64.powi(k)),
            Just(0.0),
            Just(-0.0),
            Just(1e-300),
            Just(6.7e7 + 0.123456789),
        ]
    }

    proptest! {
        /// The column and the repr give the first implementations' text
        /// (which parsed `%.8f` back to decide) for every double.
        #[test]
        fn columns_and_repr_equal_the_parsing_implementations(x in column_values()) {
            let mut column = String::new();
            write_column_real(&mut column, x);
            prop_assert_eq!(column, reference_column_real(x));
            prop_assert_eq!(python_repr(x), reference_python_repr(x));
        }
    }

    #[test]
    fn python_repr_matches_python() {
        // Expected strings are what CPython 3.11 prints for repr(x).
        let cases = [
            (0.0, "0.0"),
            (-0.0, "-0.0"),
            (1.0, "1.0"),
            (0.1, "0.1"),
            (-2.5, "-2.5"),
            (1e-5, "1e-05"),
            (1.5e-5, "1.5e-05"),
            (0.0001, "0.0001"),
            (1e15, "1000000000000000.0"),
            (1e16, "1e+16"),
            (1.2345678901234568e17, "1.2345678901234568e+17"),
            (5.784133470105959, "5.784133470105959"),
            (31.08408780295671, "31.08408780295671"),
            (f64::INFINITY, "inf"),
            (-1e-300, "-1e-300"),
            (123456.789, "123456.789"),
        ];
        for (x, expected) in cases {
            assert_eq!(python_repr(x), expected, "{x:e}");
        }
    }

    #[test]
    fn comment_line_is_split_as_ase_splits_it() -> Result<(), String> {
        let pairs = split_key_values(
            r#"a=1 b = "two words" c={x y} d='q' flag e="say \"hi\"" f=x=y g="" h=1 last="""#,
        )?;
        let seen: Vec<(String, Option<String>)> =
            pairs.into_iter().map(|p| (p.key, p.value)).collect();
        let expected = [
            ("a", Some("1")),
            ("b", Some("two words")),
            ("c", Some("x y")),
            ("d", Some("q")),
            ("flag", None),
            ("e", Some("say \"hi\"")),
            ("f", Some("x=y")),
            // ASE's quirk: an empty value swallows the next pair.
            ("g", Some("h=1")),
            ("last", Some("")),
        ];
        let expected: Vec<(String, Option<String>)> = expected
            .iter()
            .map(|(k, v)| (k.to_string(), v.map(str::to_string)))
            .collect();
        assert_eq!(seen, expected);
        Ok(())
    }

    #[test]
    fn values_are_typed_as_ase_types_them() {
        assert_eq!(classify_value("k", "5"), InfoValue::Int(5));
        assert_eq!(classify_value("k", "-5.0"), InfoValue::Real(-5.0));
        assert_eq!(classify_value("k", "1e3"), InfoValue::Real(1000.0));
        assert_eq!(
            classify_value("k", "1 2,3"),
            InfoValue::IntArray(vec![1, 2, 3])
        );
        assert_eq!(
            classify_value("k", "1 2.5"),
            InfoValue::RealArray(vec![1.0, 2.5])
        );
        assert_eq!(classify_value("k", "T"), InfoValue::Bool(true));
        assert_eq!(classify_value("k", "False"), InfoValue::Bool(false));
        assert_eq!(
            classify_value("k", "T F TRUE"),
            InfoValue::BoolArray(vec![true, false, true])
        );
        assert_eq!(classify_value("k", "t"), InfoValue::Str("t".into()));
        assert_eq!(classify_value("k", "1_000"), InfoValue::Int(1000));
        assert_eq!(classify_value("k", "1_0.5"), InfoValue::Real(10.5));
        assert_eq!(classify_value("k", "1__0"), InfoValue::Str("1__0".into()));
        assert_eq!(classify_value("k", "_1"), InfoValue::Str("_1".into()));
        assert_eq!(classify_value("k", ""), InfoValue::IntArray(vec![]));
        assert_eq!(classify_value("uid", "5"), InfoValue::Str("5".into()));
        assert_eq!(
            classify_value("k", "_JSON [1, 2]"),
            InfoValue::IntArray(vec![1, 2])
        );
        assert_eq!(
            classify_value("k", "_JSON \"7\""),
            InfoValue::Str("7".into())
        );
        assert_eq!(
            classify_value("k", "_JSON {\"a\": 1}"),
            InfoValue::Str("_JSON {\"a\": 1}".into())
        );
    }

    #[test]
    fn plain_xyz_reads_as_gas_phase() -> Result<(), ReadError> {
        let frames = parse(
            "3\nwater, from a textbook\nO 0 0 0 -0.8\nh 0.757 0.586 0\nH -0.757 0.586 0\n",
            "water.xyz",
        )?;
        let s = &frames[0];
        assert_eq!(s.numbers, vec![8, 1, 1]);
        assert_eq!(s.cell, None);
        assert_eq!(s.pbc, [false; 3]);
        assert_eq!(
            s.info.get("comment"),
            Some(&InfoValue::Str("water, from a textbook".into()))
        );
        assert!(s.arrays.is_empty());
        Ok(())
    }

    #[test]
    fn species_in_any_case_or_as_numbers() -> Result<(), ReadError> {
        let frames = parse("4\n\nAG 0 0 0\nag 0 0 1\n79 0 0 2\nc 0 0 3\n", "s.xyz")?;
        assert_eq!(frames[0].numbers, vec![47, 47, 79, 6]);
        let frames = parse("2\nProperties=Z:I:1:pos:R:3\n6 0 0 0\n1 0 0 1\n", "z.xyz")?;
        assert_eq!(frames[0].numbers, vec![6, 1]);
        Ok(())
    }

    #[test]
    fn extended_xyz_fields_and_round_trip() -> Result<(), Box<dyn std::error::Error>> {
        let text = "2\n\
            Lattice=\"10.0 0.0 0.0 0.0 10.0 0.0 1.5 0.0 12.0\" Properties=species:S:1:pos:R:3:move_mask:L:1:tags:I:1:forces:R:3:kind:S:1 energy=-3.25 note=\"two words\" step=7 done stress=\"1 0 0 0 1 0 0 0 1\" pbc=\"T T F\"\n\
            Ag 0.1 0.2 0.3 F 1 0.5 -0.5 0.0 bulk\n\
            C  1.1 1.2 1.3 T 0 0.0 0.0 1e-3 ads\n";
        let frames = parse(text, "x.extxyz")?;
        let s = &frames[0];
        assert_eq!(s.numbers, vec![47, 6]);
        assert_eq!(s.fixed, vec![true, false]);
        assert_eq!(s.tags, vec![1, 0]);
        assert_eq!(s.pbc, [true, true, false]);
        assert_eq!(
            s.cell.map(|c| *c.vectors()),
            Some([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [1.5, 0.0, 12.0]])
        );
        assert_eq!(s.energy(), Some(-3.25));
        assert_eq!(
            s.info.get("note"),
            Some(&InfoValue::Str("two words".into()))
        );
        assert_eq!(s.info.get("step"), Some(&InfoValue::Int(7)));
        assert_eq!(s.info.get("done"), Some(&InfoValue::Bool(true)));
        assert_eq!(
            s.info.get("stress"),
            Some(&InfoValue::IntArray(vec![1, 0, 0, 0, 1, 0, 0, 0, 1]))
        );
        assert_eq!(
            s.arrays.get("forces"),
            Some(&PerAtom::Real {
                columns: 3,
                values: vec![0.5, -0.5, 0.0, 0.0, 0.0, 1e-3]
            })
        );
        assert_eq!(
            s.arrays.get("kind"),
            Some(&PerAtom::Str {
                columns: 1,
                values: vec!["bulk".into(), "ads".into()]
            })
        );
        let written = to_extxyz_string(&frames)?;
        assert_eq!(parse(&written, "again.extxyz")?, frames);
        Ok(())
    }

    #[test]
    fn full_precision_survives_writing() -> Result<(), Box<dyn std::error::Error>> {
        let mut s = Structure::new(
            vec![1, 8],
            vec![[0.1 + 0.2, 1.0 / 3.0, -1e-9], [1e9 + 0.5, 0.0, -0.0]],
        );
        s.info.insert("energy".into(), InfoValue::Real(-1.0 / 7.0));
        s.info.insert("label".into(), InfoValue::Str("42".into()));
        s.info.insert("empty".into(), InfoValue::Str(String::new()));
        s.info.insert("one".into(), InfoValue::RealArray(vec![2.0]));
        s.info
            .insert("lines".into(), InfoValue::Str("a\nb \\ \"c\"".into()));
        let text = to_extxyz_string(std::slice::from_ref(&s))?;
        let back = parse(&text, "p.extxyz")?;
        assert_eq!(back, vec![s]);
        assert_eq!(back[0].positions[1][2].to_bits(), (-0.0f64).to_bits());
        Ok(())
    }

    #[test]
    fn writer_rejects_what_it_cannot_write() {
        let mut s = Structure::new(vec![1], vec![[0.0; 3]]);
        s.tags.push(1);
        let mut sink = Vec::new();
        assert!(write_extxyz(&mut sink, &[s]).is_err());
        assert!(sink.is_empty());
        let mut s = Structure::new(vec![1], vec![[0.0; 3]]);
        s.info.insert("pbc".into(), InfoValue::Bool(true));
        assert!(write_extxyz(&mut sink, &[s]).is_err());
        let mut s = Structure::new(vec![1], vec![[0.0; 3]]);
        s.arrays.insert(
            "a:b".into(),
            PerAtom::Int {
                columns: 1,
                values: vec![1],
            },
        );
        assert!(write_extxyz(&mut sink, &[s]).is_err());
        assert!(sink.is_empty());
    }

    #[test]
    fn atomic_write_replaces_the_file_whole() -> std::io::Result<()> {
        let directory =
            std::env::temp_dir().join(format!("atoms-io-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&directory)?;
        let path = directory.join("out.extxyz");
        std::fs::write(&path, "old")?;
        let s = Structure::new(vec![6], vec![[0.0, 0.0, 0.0]]);
        write_file_atomic(&path, std::slice::from_ref(&s))?;
        assert_eq!(std::fs::read_to_string(&path)?, to_extxyz_string(&[s])?);
        // A failed write leaves the old file and no temporary behind.
        let mut bad = Structure::new(vec![6], vec![[0.0; 3]]);
        bad.fixed.clear();
        assert!(write_file_atomic(&path, &[bad]).is_err());
        write_atomic(&path, b"new")?;
        assert_eq!(std::fs::read_to_string(&path)?, "new");
        let leftovers: Vec<_> = std::fs::read_dir(&directory)?
            .filter_map(Result::ok)
            .map(|e| e.file_name())
            .collect();
        assert_eq!(leftovers.len(), 1, "{leftovers:?}");
        assert!(write_atomic(&directory.join("missing/x"), b"x").is_err());
        std::fs::remove_dir_all(&directory)?;
        Ok(())
    }
}
