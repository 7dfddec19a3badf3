//! Errors that point into the scenario file: `FILE:LINE: `KEY`: message`.

use std::fmt;
use std::path::{Path, PathBuf};

use toml::de::{DeTable, DeValue};

/// One step of a key path: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seg {
    /// A key of a table.
    Key(String),
    /// An index into an array (of tables).
    Index(usize),
}

/// A key path in the scenario, such as `load[1].sphere`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct KeyPath(pub Vec<Seg>);

impl KeyPath {
    /// The path of a top-level key.
    pub fn root(key: &str) -> Self {
        Self(vec![Seg::Key(key.to_string())])
    }
    /// The `i`-th element of the array of tables `key`.
    pub fn item(key: &str, i: usize) -> Self {
        Self(vec![Seg::Key(key.to_string()), Seg::Index(i)])
    }
    /// This path extended by a key.
    pub fn key(&self, key: &str) -> Self {
        let mut v = self.0.clone();
        v.push(Seg::Key(key.to_string()));
        Self(v)
    }
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (n, s) in self.0.iter().enumerate() {
            match s {
                Seg::Key(k) if n == 0 => write!(f, "{k}")?,
                Seg::Key(k) => write!(f, ".{k}")?,
                Seg::Index(i) => write!(f, "[{i}]")?,
            }
        }
        Ok(())
    }
}

/// A scenario that could not be loaded or built, with where in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The scenario file as given.
    pub file: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// The key, when known.
    pub key: Option<String>,
    /// What is wrong, one line.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        write!(f, ": ")?;
        if let Some(k) = self.key.as_ref().filter(|k| !k.is_empty()) {
            write!(f, "`{k}`: ")?;
        }
        write!(f, "{}", self.message.replace('\n', " "))
    }
}

impl std::error::Error for ScenarioError {}

/// The text of a scenario file, to turn key paths and byte offsets into
/// line numbers.
#[derive(Debug, Clone)]
pub struct Source {
    /// The file as given on the command line.
    pub file: PathBuf,
    /// Its text.
    pub text: String,
}

impl Source {
    /// Wraps a file's text.
    pub fn new(file: &Path, text: String) -> Self {
        Self {
            file: file.to_path_buf(),
            text,
        }
    }

    /// The 1-based line of a byte offset.
    pub fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.text.len());
        self.text.as_bytes()[..end]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1
    }

    /// The line where `path` is written (or its deepest written parent).
    pub fn locate(&self, path: &KeyPath) -> Option<usize> {
        let table = DeTable::parse(&self.text).ok()?;
        let doc = toml::Spanned::new(table.span(), DeValue::Table(table.into_inner()));
        let mut cur = &doc;
        let mut best = None;
        for seg in &path.0 {
            let next = match seg {
                Seg::Key(k) => cur.get_ref().get(k.as_str()),
                Seg::Index(i) => cur.get_ref().get(*i),
            };
            match next {
                Some(n) => {
                    cur = n;
                    best = Some(self.line_of(n.span().start));
                }
                None => break,
            }
        }
        best
    }

    /// An error at `path`.
    pub fn error(&self, path: &KeyPath, message: impl Into<String>) -> ScenarioError {
        ScenarioError {
            file: self.file.clone(),
            line: self.locate(path),
            key: Some(path.to_string()),
            message: message.into(),
        }
    }
}
