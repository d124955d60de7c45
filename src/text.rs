//! Every text file evox parses (YAML, TOML, XML, CSV, JSON) is read through here first: a size
//! limit, checked before the file is read, and a nesting limit, checked before a parser runs.
//! Parsers recurse or backtrack on deep nesting (a 400 KB `metadata.yaml` of nested flow sequences
//! kept a YAML parser busy for 140 s), so a file over either limit is refused at once, by name.

use std::io::Read;
use std::path::{Path, PathBuf};

/// The largest text file evox reads: configs, manifests and bag metadata are kilobytes.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;

/// The deepest nesting a text file may have: brackets and braces (YAML flow collections, TOML
/// arrays and inline tables, JSON), XML elements, or YAML block levels (indentation). evox's own
/// files nest at most 6 deep.
pub const MAX_NESTING: usize = 64;

/// The syntax whose nesting is counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Syntax {
    /// `[` and `{` outside strings and comments, and indentation levels.
    Yaml,
    /// `[` and `{` outside strings and comments (TOML, JSON).
    Brackets,
    /// Elements open at once.
    Xml,
    /// No nesting (CSV).
    Flat,
}

/// Why a text file was not read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TextError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {size} bytes, over the limit of {MAX_TEXT_BYTES} bytes for a text file", path.display())]
    TooLarge { path: PathBuf, size: u64 },
    #[error("{}: line {line} nests deeper than the limit of {MAX_NESTING} levels", path.display())]
    TooDeep { path: PathBuf, line: usize },
    #[error("{}: not UTF-8 text", path.display())]
    NotUtf8 { path: PathBuf },
}

/// Reads `path` as text of `syntax`, within [`MAX_TEXT_BYTES`] and [`MAX_NESTING`].
pub fn read(path: &Path, syntax: Syntax) -> Result<String, TextError> {
    let io = |source| TextError::Io { path: path.into(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    // Also bounds what a FIFO or a growing file could give, which their metadata does not tell.
    file.take(MAX_TEXT_BYTES + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > MAX_TEXT_BYTES {
        let size = std::fs::metadata(path).map_or(bytes.len() as u64, |m| m.len().max(bytes.len() as u64));
        return Err(TextError::TooLarge { path: path.into(), size });
    }
    let text = String::from_utf8(bytes).map_err(|_| TextError::NotUtf8 { path: path.into() })?;
    check(&text, syntax).map_err(|line| TextError::TooDeep { path: path.into(), line })?;
    Ok(text)
}

/// Checks `text` against [`MAX_NESTING`]; the 1-based line where it is first exceeded.
pub fn check(text: &str, syntax: Syntax) -> Result<(), usize> {
    match syntax {
        Syntax::Yaml => brackets(text, true).and_then(|()| indentation(text)),
        Syntax::Brackets => brackets(text, false),
        Syntax::Xml => elements(text),
        Syntax::Flat => Ok(()),
    }
}

/// Depth of `[`/`{` outside quoted strings and `#` comments.
fn brackets(text: &str, yaml: bool) -> Result<(), usize> {
    let (mut depth, mut line) = (0usize, 1usize);
    let mut chars = text.chars().peekable();
    let mut quote: Option<char> = None;
    while let Some(c) = chars.next() {
        if c == '\n' {
            line += 1;
        }
        match quote {
            Some('"') if c == '\\' => {
                chars.next();
            }
            // YAML single-quoted strings escape a quote by doubling it, which this reads as
            // closing and opening again.
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '#' => {
                    for c in chars.by_ref() {
                        if c == '\n' {
                            line += 1;
                            break;
                        }
                    }
                }
                '[' | '{' => {
                    depth += 1;
                    if depth > MAX_NESTING {
                        return Err(line);
                    }
                }
                ']' | '}' => depth = depth.saturating_sub(1),
                _ => {}
            },
        }
        // A YAML plain scalar may hold an apostrophe ("it's"); a quote never spans lines there.
        if yaml && c == '\n' && quote == Some('\'') {
            quote = None;
        }
    }
    Ok(())
}

/// YAML block nesting: each level indents by at least one column, so a line indented by more
/// than two columns per allowed level nests too deep.
fn indentation(text: &str) -> Result<(), usize> {
    for (n, l) in text.lines().enumerate() {
        let indent = l.len() - l.trim_start_matches([' ', '-']).len();
        if indent > 2 * MAX_NESTING && !l.trim().is_empty() {
            return Err(n + 1);
        }
    }
    Ok(())
}

/// XML elements open at once: `<name` opens, `</` and `/>` close; declarations, comments and
/// processing instructions do neither.
fn elements(text: &str) -> Result<(), usize> {
    let b = text.as_bytes();
    let (mut depth, mut line) = (0usize, 1usize);
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'\n' => line += 1,
            b'<' => match b.get(i + 1) {
                Some(b'/') => depth = depth.saturating_sub(1),
                Some(b'!' | b'?') => {}
                Some(_) => {
                    depth += 1;
                    if depth > MAX_NESTING {
                        return Err(line);
                    }
                }
                None => {}
            },
            b'/' if b.get(i + 1) == Some(&b'>') => depth = depth.saturating_sub(1),
            _ => {}
        }
        i += 1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nesting_is_counted_outside_strings_and_comments() {
        let deep = |n: usize| format!("a: {}{}", "[".repeat(n), "]".repeat(n));
        assert_eq!(check(&deep(MAX_NESTING), Syntax::Yaml), Ok(()));
        assert_eq!(check(&deep(MAX_NESTING + 1), Syntax::Yaml), Err(1));
        assert_eq!(check(&format!("x = \"{}\" # {}\ny = 1", "[".repeat(500), "{".repeat(500)), Syntax::Brackets), Ok(()));
        assert_eq!(check(&format!("a: it's\nb: {}", "[".repeat(100)), Syntax::Yaml), Err(2));
        let indented: String = (0..200).map(|i| format!("{}k{i}:\n", " ".repeat(i))).collect();
        assert_eq!(check(&indented, Syntax::Yaml), Err(2 * MAX_NESTING + 2));
        let xml = |n: usize| format!("<?xml version=\"1.0\"?><!-- c -->{}<leaf/>{}", "<n a=\"1\">".repeat(n), "</n>".repeat(n));
        assert_eq!(check(&xml(MAX_NESTING - 1), Syntax::Xml), Ok(()));
        assert_eq!(check(&xml(MAX_NESTING + 1), Syntax::Xml), Err(1));
    }

    #[test]
    fn a_file_over_the_size_limit_is_refused_unread() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.toml");
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(MAX_TEXT_BYTES + 10).unwrap();
        let e = read(&path, Syntax::Brackets).unwrap_err().to_string();
        assert!(e.contains("big.toml") && e.contains(&MAX_TEXT_BYTES.to_string()), "{e}");
        std::fs::write(&path, "a = [[1]]\n").unwrap();
        assert_eq!(read(&path, Syntax::Brackets).unwrap(), "a = [[1]]\n");
    }
}
