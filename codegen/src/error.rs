//! Diagnostics: spec errors with a `PATH:LINE:COL` location, collected per file and rendered rustc-style.

use std::fmt;

/// A location in a spec file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Loc {
    /// Path as given to the generator (relative paths stay relative).
    pub path: String,
    pub line: usize,
    pub col: usize,
    /// The text of that line, for the rendered excerpt.
    pub line_text: String,
}

/// One spec error.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Diagnostic {
    pub loc: Loc,
    pub message: String,
    /// Extra lines (`= note: ...`).
    pub notes: Vec<String>,
    /// Warnings do not fail generation.
    pub warning: bool,
}

/// All diagnostics of one run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Errors(pub Vec<Diagnostic>);

impl Errors {
    /// True when some diagnostic is an error (not a warning).
    pub fn has_errors(&self) -> bool {
        self.0.iter().any(|d| !d.warning)
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Spec text and paths are the user's: what could move the cursor, end a line or reorder text on a terminal is shown escaped.
        let safe = |s: &str| crate::ident::printable(s, false).replace("\\u{9}", "\t");
        let kind = if self.warning { "warning" } else { "error" };
        writeln!(f, "{kind}: {}", safe(&self.message))?;
        let l = &self.loc;
        let gutter = " ".repeat(l.line.to_string().len());
        writeln!(f, "{gutter}--> {}:{}:{}", safe(&l.path), l.line, l.col)?;
        writeln!(f, "{gutter} |")?;
        writeln!(f, "{} | {}", l.line, safe(&l.line_text))?;
        writeln!(f, "{gutter} | {}^", " ".repeat(l.col.saturating_sub(1)))?;
        for n in &self.notes {
            writeln!(f, "{gutter} = note: {}", safe(n))?;
        }
        Ok(())
    }
}

impl fmt::Display for Errors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for d in &self.0 {
            writeln!(f, "{d}")?;
        }
        let n = self.0.iter().filter(|d| !d.warning).count();
        if n > 0 {
            writeln!(
                f,
                "error: could not generate laws due to {n} previous error{}",
                if n == 1 { "" } else { "s" }
            )?;
        }
        Ok(())
    }
}

impl std::error::Error for Errors {}

/// Maps byte offsets of one file to line and column (1-based, columns in characters).
#[derive(Clone, Debug)]
pub struct SourceMap {
    pub path: String,
    pub text: String,
    line_starts: Vec<usize>,
}

impl SourceMap {
    /// Indexes a file's text.
    pub fn new(path: &str, text: &str) -> SourceMap {
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        SourceMap {
            path: path.to_string(),
            text: text.to_string(),
            line_starts,
        }
    }

    /// The location of a byte offset.
    pub fn loc(&self, offset: usize) -> Loc {
        let offset = offset.min(self.text.len());
        let line = self.line_starts.partition_point(|&s| s <= offset).max(1);
        let start = self.line_starts[line - 1];
        let end = self
            .line_starts
            .get(line)
            .map_or(self.text.len(), |&e| e.saturating_sub(1));
        let line_text = self.text[start..end.max(start)]
            .trim_end_matches('\r')
            .to_string();
        let col = self.text[start..offset].chars().count() + 1;
        Loc {
            path: self.path.clone(),
            line,
            col,
            line_text,
        }
    }

    /// An error at a byte offset.
    pub fn error(&self, offset: usize, message: impl Into<String>) -> Diagnostic {
        Diagnostic {
            loc: self.loc(offset),
            message: message.into(),
            notes: vec![],
            warning: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_map_to_one_based_lines_and_columns() {
        let m = SourceMap::new("a.toml", "ab\ncdé f\n");
        let l = m.loc(7);
        assert_eq!((l.line, l.col, l.line_text.as_str()), (2, 4, "cdé f"));
        assert_eq!(m.loc(0).line, 1);
    }
}
