//! The only module that touches symbolica: converts expressions to atoms and back, differentiates, expands and factors, all behind one process-wide lock.
//!
//! Unlicensed symbolica allows one thread per user at a time and aborts a second one, so every use goes through [`Cas::acquire`]:
//! a mutex keeps threads of this process apart and an exclusive file lock makes a second process (two `cargo build`s started together) wait.
//! The lock is held until the process exits, because symbolica's own claim lasts that long.

use crate::error::Problem;
use crate::expr::{self, Expr, SymId};
use std::sync::Mutex;
use symbolica::atom::{Atom, AtomCore};
use symbolica::printer::PrintOptions;
use symbolica::{symbol, try_parse};

/// A symbolic expression held by symbolica, opaque outside this module: the other stages combine it with `+` and `*` and hand it back to [`Cas`],
/// so no public type of the pipeline names a symbolica type.
#[derive(Clone, Debug)]
pub struct Sym(Atom);

impl Sym {
    /// True when the expression is literally zero (no simplification beyond symbolica's normal form).
    pub(crate) fn is_zero(&self) -> bool {
        self.0.is_zero()
    }
}

impl std::ops::Add for Sym {
    type Output = Sym;
    fn add(self, o: Sym) -> Sym {
        Sym(self.0 + o.0)
    }
}

impl std::ops::Sub for Sym {
    type Output = Sym;
    fn sub(self, o: Sym) -> Sym {
        Sym(self.0 - o.0)
    }
}

impl std::ops::AddAssign for Sym {
    fn add_assign(&mut self, o: Sym) {
        self.0 = &self.0 + &o.0;
    }
}

impl std::ops::Mul<&Sym> for Sym {
    type Output = Sym;
    fn mul(self, o: &Sym) -> Sym {
        Sym(self.0 * &o.0)
    }
}

impl std::ops::Mul<&Sym> for &Sym {
    type Output = Sym;
    fn mul(self, o: &Sym) -> Sym {
        Sym(&self.0 * &o.0)
    }
}

impl std::ops::Mul<Sym> for &Sym {
    type Output = Sym;
    fn mul(self, o: Sym) -> Sym {
        Sym(&self.0 * &o.0)
    }
}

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

/// symbolica's 15-line restricted-mode notice is replaced by one line of ours, before its first use in this process: projects built on
/// symbolica set `SYMBOLICA_HIDE_BANNER` for their own process, and the terms still reach the user.
fn quiet_banner() {
    if std::env::var_os("SYMBOLICA_LICENSE").is_none() {
        std::env::set_var("SYMBOLICA_HIDE_BANNER", "1");
        eprintln!("note: feedlin's generator uses symbolica unlicensed (non-commercial use only, one symbolica thread at a time); set SYMBOLICA_LICENSE for a licensed instance");
    }
}

/// Takes std's advisory lock on the file (flock on Unix, LockFileEx on Windows), blocking until the other process releases it; a
/// wait of more than a second is said on stderr once, so a build that seems to hang says what it waits for.
fn wait_for_lock(f: &std::fs::File, path: &std::path::Path) -> Result<(), String> {
    let start = std::time::Instant::now();
    loop {
        match f.try_lock() {
            Ok(()) => return Ok(()),
            Err(std::fs::TryLockError::WouldBlock) if start.elapsed().as_secs_f64() < 1.0 => {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            Err(std::fs::TryLockError::WouldBlock) => break,
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(format!("cannot lock {}: {e}", path.display()))
            }
        }
    }
    eprintln!(
        "waiting for another feedlin-codegen process to release {}",
        path.display()
    );
    f.lock()
        .map_err(|e| format!("cannot lock {}: {e}", path.display()))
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
            wait_for_lock(&f, &path)?;
            *guard = Some(f);
            quiet_banner();
        }
        Ok(Cas { _private: () })
    }

    /// Converts an expression to an atom (symbol k becomes `vk`).
    pub fn atom(&self, e: &Expr) -> Result<Sym, Problem> {
        let text = e.to_symbolica();
        try_parse!(&text)
            .map(Sym)
            .map_err(|err| Problem::Unreadable {
                detail: format!("symbolica could not read `{text}`: {err}"),
            })
    }

    /// Converts an atom back to an expression; a function symbolica could not differentiate (`der(...)`) is an error naming it.
    /// Every read-back is charged to the work budget ([`Cas::begin`]), and a constant that does not fit an f64 is an error.
    pub fn expr(&self, a: &Sym) -> Result<Expr, Problem> {
        let text = format!("{}", a.0.printer(PrintOptions::file_no_namespace()));
        let e = self.read_back(&text)?;
        self.charge(&e)?;
        Ok(e)
    }

    fn read_back(&self, text: &str) -> Result<Expr, Problem> {
        budget::check_text(text.len())?;
        let lookup = |name: &str| {
            name.strip_prefix('v')
                .and_then(|d| d.parse::<usize>().ok())
                .map(SymId::new)
        };
        expr::parse(text, &lookup, true).map_err(|e| match e.kind {
            expr::ParseErrorKind::UnknownFunction(function) => Problem::NoDerivative { function },
            other => Problem::Unreadable {
                detail: format!(
                    "cannot read back symbolica output ({other:?}) in `{}`",
                    truncate(text)
                ),
            },
        })
    }

    /// d a / d symbol k.
    pub fn derivative(&self, a: &Sym, k: SymId) -> Sym {
        Sym(a.0.derivative(symbol!(&format!("v{k}"))))
    }

    /// Substitutes symbol k by an atom.
    pub fn replace(&self, a: &Sym, k: SymId, by: &Sym) -> Sym {
        Sym(a.0.replace(symbol!(&format!("v{k}"))).with(by.0.clone()))
    }

    /// True when the expanded atom is exactly zero.
    /// An expansion larger than the budget allows is not attempted: the answer is `false` and the next read-back reports the budget error.
    pub fn expands_to_zero(&self, a: &Sym) -> bool {
        if !self.affordable_expansion(&a.0) {
            return false;
        }
        a.0.expand().is_zero()
    }

    /// The factored form (a product of powers of irreducible factors over the rationals, functions treated as variables).
    /// Like [`Cas::expands_to_zero`], a factorisation over the budget is skipped (the atom comes back unchanged) and reported by the next read-back.
    pub fn factor(&self, a: &Sym) -> Sym {
        if !self.affordable_expansion(&a.0) {
            return a.clone();
        }
        Sym(a.0.factor())
    }

    /// The expanded atom; unchanged when the expansion is over the budget.
    pub fn expand(&self, a: &Sym) -> Sym {
        if !self.affordable_expansion(&a.0) {
            return a.clone();
        }
        Sym(a.0.expand())
    }

    /// An integer.
    pub fn int(&self, n: i64) -> Sym {
        Sym(Atom::num(n))
    }
}

/// Limits on the work one spec can make the symbolic stage do, so that no spec runs for minutes or exhausts memory.
/// The limits are counts, not times, so the same spec is accepted or refused on every machine; [`Cas::begin`] starts a fresh budget for each spec.
impl Cas {
    /// Starts the budget of one spec (called by [`crate::generate`]).
    pub fn begin(&self) {
        budget::reset();
    }

    /// What the spec's symbolic work came to, for a work-budget error: the stage it was in, the nodes read back so far and the largest
    /// single expression among them (issue 34: say what grows).
    pub(crate) fn budget_note(&self, during: &str) -> String {
        let (nodes, _) = budget::snapshot();
        let largest = budget::LARGEST.load(std::sync::atomic::Ordering::Relaxed);
        format!(
            "while {during}: {nodes} expression nodes read back from symbolica (limit {}), the largest single expression {largest} nodes; the expressions derived from this entry grow faster than the budget allows",
            budget::MAX_NODES
        )
    }

    /// Runs `f` as an optional refinement: when it gives None, or refused an expansion on the way, the budget is restored to where it was and
    /// the answer is None, so abandoned work (a refused expansion, a read-back over the limits) neither counts against the spec nor makes the
    /// next read-back report a budget error.
    pub fn tentatively<T>(&self, f: impl FnOnce() -> Option<T>) -> Option<T> {
        let saved = budget::snapshot();
        let r = f().filter(|_| budget::snapshot().1 == saved.1);
        if r.is_none() {
            budget::restore(saved);
        }
        r
    }

    /// Runs `f`, turning a panic inside (symbolica's, or any other) into an error instead of a crash; the default panic message is silenced meanwhile.
    pub fn contain<T>(&self, f: impl FnOnce() -> T) -> Result<T, String> {
        contain(f)
    }

    fn charge(&self, e: &Expr) -> Result<(), Problem> {
        if let Some(value) = e.first_non_finite() {
            return Err(Problem::ConstantOverflow { value });
        }
        budget::charge(e.node_count())
    }

    fn affordable_expansion(&self, a: &Atom) -> bool {
        let text = format!("{}", a.printer(PrintOptions::file_no_namespace()));
        match self.read_back(&text) {
            Ok(e) => budget::expansion(e.expanded_terms()),
            // The next read-back reports why.
            Err(_) => false,
        }
    }
}

/// Runs `f`, turning a panic into an error with its message; the panic hook is silenced while inside, so nothing is printed for a contained panic.
/// The hook is process-wide: a panic of another thread in the meantime is silent too (symbolica work is single-threaded, so there is none in practice).
pub fn contain<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    std::panic::set_hook(previous);
    result.map_err(|payload| {
        payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into())
    })
}

/// The counters behind the work budget. They are process-wide because symbolica work happens on one thread at a time.
mod budget {
    use crate::error::Problem;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    /// Expression nodes read back from symbolica per spec; the largest bundled model (trirotor) reads back about 200,000 (0.4 s).
    pub const MAX_NODES: u64 = 5_000_000;
    /// Printed size of one derived quantity.
    pub(crate) const MAX_TEXT: usize = 8 << 20;
    /// Terms one expansion or factorisation may produce (an upper estimate, see `Expr::expanded_terms`); the trirotor's det beta estimates 3.5 million.
    pub(crate) const MAX_EXPANDED_TERMS: f64 = 30_000_000.0;

    static NODES: AtomicU64 = AtomicU64::new(0);
    /// The largest single read-back, for saying what grew when the budget is exceeded.
    pub(crate) static LARGEST: AtomicU64 = AtomicU64::new(0);
    /// Set when an expansion was refused, so the next read-back reports it.
    static REFUSED: AtomicBool = AtomicBool::new(false);

    pub(crate) fn reset() {
        NODES.store(0, Ordering::Relaxed);
        LARGEST.store(0, Ordering::Relaxed);
        REFUSED.store(false, Ordering::Relaxed);
    }

    pub(crate) fn snapshot() -> (u64, bool) {
        (
            NODES.load(Ordering::Relaxed),
            REFUSED.load(Ordering::Relaxed),
        )
    }

    pub(crate) fn restore((nodes, refused): (u64, bool)) {
        NODES.store(nodes, Ordering::Relaxed);
        REFUSED.store(refused, Ordering::Relaxed);
    }

    fn exceeded(detail: String) -> Problem {
        Problem::WorkBudget { detail }
    }

    pub(crate) fn check_text(len: usize) -> Result<(), Problem> {
        if REFUSED.load(Ordering::Relaxed) {
            return Err(exceeded(format!(
                "an expansion or factorisation would produce more than {MAX_EXPANDED_TERMS} terms"
            )));
        }
        if len > MAX_TEXT {
            return Err(exceeded(format!(
                "a derived expression prints to {len} bytes (limit {MAX_TEXT})"
            )));
        }
        Ok(())
    }

    pub(crate) fn charge(nodes: usize) -> Result<(), Problem> {
        LARGEST.fetch_max(nodes as u64, Ordering::Relaxed);
        let total = NODES.fetch_add(nodes as u64, Ordering::Relaxed) + nodes as u64;
        if total > MAX_NODES {
            return Err(exceeded(format!(
                "more than {MAX_NODES} expression nodes derived"
            )));
        }
        Ok(())
    }

    pub fn expansion(terms: f64) -> bool {
        let ok = terms <= MAX_EXPANDED_TERMS;
        if !ok {
            REFUSED.store(true, Ordering::Relaxed);
        }
        ok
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
