//! The only module that touches symbolica: converts expressions to atoms and back, differentiates, expands and factors, all behind one process-wide lock.
//!
//! Unlicensed symbolica allows one thread per user at a time and aborts a second one, so every use goes through [`Cas::acquire`]:
//! a mutex keeps threads of this process apart and an exclusive file lock makes a second process (two `cargo build`s started together) wait.
//! The lock is held until the process exits, because symbolica's own claim lasts that long.

use crate::expr::{self, Expr};
use std::sync::Mutex;
use symbolica::atom::{Atom, AtomCore};
use symbolica::printer::PrintOptions;
use symbolica::{symbol, try_parse};

/// Proof that this thread may use symbolica.
pub struct Cas {
    _private: (),
}

static FILE_LOCK: Mutex<Option<std::fs::File>> = Mutex::new(None);

/// Path of the cross-process lock file; `FEEDLIN_LOCK_DIR` moves it (it must be shared by all processes of one user).
fn lock_path() -> std::path::PathBuf {
    let dir = std::env::var_os("FEEDLIN_LOCK_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    dir.join("feedlin-symbolica.lock")
}

impl Cas {
    /// Waits until this process may use symbolica, then returns the token.
    /// Threads of one process must use symbolica one after another (the test harness with one test thread does), never at the same time.
    pub fn acquire() -> Result<Cas, String> {
        let mut guard = FILE_LOCK
            .lock()
            .map_err(|_| "symbolica lock poisoned".to_string())?;
        if guard.is_none() {
            let path = lock_path();
            let f = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .map_err(|e| format!("cannot open lock file {}: {e}", path.display()))?;
            // std's advisory lock (flock on Unix, LockFileEx on Windows): blocks until the other process exits.
            f.lock()
                .map_err(|e| format!("cannot lock {}: {e}", path.display()))?;
            *guard = Some(f);
        }
        Ok(Cas { _private: () })
    }

    /// Converts an expression to an atom (symbol k becomes `vk`).
    pub fn atom(&self, e: &Expr) -> Result<Atom, String> {
        let text = e.to_symbolica();
        try_parse!(&text).map_err(|err| format!("symbolica could not read `{text}`: {err}"))
    }

    /// Converts an atom back to an expression; a function symbolica could not differentiate (`der(...)`) is an error naming it.
    pub fn expr(&self, a: &Atom) -> Result<Expr, String> {
        let text = format!("{}", a.printer(PrintOptions::file_no_namespace()));
        let lookup = |name: &str| name.strip_prefix('v').and_then(|d| d.parse::<usize>().ok());
        expr::parse(&text, &lookup, true).map_err(|e| match e.kind {
            expr::ParseErrorKind::UnknownFunction(f) => {
                format!("function `{f}` has no known derivative")
            }
            other => format!(
                "cannot read back symbolica output ({other:?}) in `{}`",
                truncate(&text)
            ),
        })
    }

    /// d a / d symbol k.
    pub fn derivative(&self, a: &Atom, k: usize) -> Atom {
        a.derivative(symbol!(&format!("v{k}")))
    }

    /// Substitutes symbol k by an atom.
    pub fn replace(&self, a: &Atom, k: usize, by: &Atom) -> Atom {
        a.replace(symbol!(&format!("v{k}"))).with(by.clone())
    }

    /// True when the expanded atom is exactly zero.
    pub fn expands_to_zero(&self, a: &Atom) -> bool {
        a.expand().is_zero()
    }

    /// The factored form (a product of powers of irreducible factors over the rationals, functions treated as variables).
    pub fn factor(&self, a: &Atom) -> Atom {
        a.factor()
    }

    /// Atom of an integer.
    pub fn int(&self, n: i64) -> Atom {
        Atom::num(n)
    }
}

fn truncate(s: &str) -> String {
    if s.len() > 200 {
        format!(
            "{}...",
            &s[..s.char_indices().nth(200).map_or(s.len(), |c| c.0)]
        )
    } else {
        s.to_string()
    }
}
