//! Output folders written whole or not at all: `simulate`, `sweep`, `montecarlo` and `montecarlo-merge` write their files into a
//! staging folder and move them into `--out-dir` only once every file is written, so a failed run leaves `--out-dir` as it was, and a
//! reused `--out-dir` never mixes two runs' files.
//!
//! - `--out-dir` missing: the files go into `PARENT/.NAME.tmp-PID` (same parent, so same file system), renamed to `--out-dir` at the
//!   end; on failure the staging folder and every parent folder this run created are removed.
//! - `--out-dir` exists: the files go into `DIR/.feedlin-staging-PID`; at the end the files of the command's own kind already in `DIR`
//!   (for `montecarlo`: `runs.csv`, `summary.json`, `run-*.json`, `histogram.*`, `scatter.*`; see [`Kind`]) are replaced by the new
//!   ones, and other files (notes, a `replay/` folder) are left alone. A folder in the way of a file (a directory named `summary.json`)
//!   is an error before anything is written; if a move fails half-way, the moved files are put back.

use super::CliError;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The files a command writes, by name: in an existing `--out-dir`, these are the previous run's, replaced as a whole.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `simulate`: `summary.json`, `caseN*.csv|json|svg|png`, `comparison*.svg|png`.
    Simulate,
    /// `sweep`: `summary.json`, `sweep_*.csv|svg|png`, `flight_*.svg|png`.
    Sweep,
    /// `montecarlo` and `montecarlo-merge`: `runs.csv`, `summary.json`, `run-*.json`, `histogram.svg|png`, `scatter.svg|png`.
    Campaign,
}

impl Kind {
    /// Whether a file of this name is one this kind of command writes.
    pub fn owns(self, name: &str) -> bool {
        let ext = |exts: &[&str]| {
            name.rsplit_once('.')
                .is_some_and(|(_, e)| exts.contains(&e))
        };
        if name == "summary.json" {
            return true;
        }
        match self {
            Kind::Simulate => {
                (name.starts_with("case")
                    && name[4..].starts_with(|c: char| c.is_ascii_digit())
                    && ext(&["csv", "json", "svg", "png"]))
                    || (name.starts_with("comparison") && ext(&["svg", "png"]))
            }
            Kind::Sweep => {
                (name.starts_with("sweep_") && ext(&["csv", "svg", "png"]))
                    || (name.starts_with("flight_") && ext(&["svg", "png"]))
            }
            Kind::Campaign => {
                name == "runs.csv"
                    || (name.starts_with("run-") && ext(&["json"]))
                    || name == "histogram.svg"
                    || name == "histogram.png"
                    || name == "scatter.svg"
                    || name == "scatter.png"
            }
        }
    }
}

/// A staging folder for one command's output; dropped without [`Staging::commit`], it removes what it wrote.
pub struct Staging {
    target: PathBuf,
    dir: PathBuf,
    kind: Kind,
    /// The target did not exist: `dir` is beside it and becomes it by one rename.
    fresh: bool,
    /// Parent folders this run created, outermost first (removed on failure).
    created: Vec<PathBuf>,
    done: bool,
}

fn failed(what: &str, path: &Path, e: std::io::Error) -> CliError {
    CliError::Failed(format!("cannot {what} {}: {e}", path.display()))
}

/// Refuses an `--out-dir` that is a file, or that holds a folder where one of this kind's files would go (before anything runs).
pub fn check(target: &Path, kind: Kind) -> Result<(), CliError> {
    match std::fs::metadata(target) {
        Ok(m) if !m.is_dir() => Err(CliError::Usage(format!(
            "--out-dir {} exists and is not a folder",
            target.display()
        ))),
        Ok(_) => {
            let entries =
                std::fs::read_dir(target).map_err(|e| failed("read the folder", target, e))?;
            for e in entries.flatten() {
                let name = e.file_name();
                if let Some(n) = name.to_str() {
                    if kind.owns(n) && e.file_type().is_ok_and(|t| t.is_dir()) {
                        return Err(CliError::Failed(format!(
                            "cannot write {}: a folder is in the way (remove it or choose another --out-dir)",
                            e.path().display()
                        )));
                    }
                }
            }
            Ok(())
        }
        Err(_) => Ok(()),
    }
}

impl Staging {
    /// Creates the staging folder for `target` (see the module doc for where).
    pub fn new(target: &Path, kind: Kind) -> Result<Staging, CliError> {
        check(target, kind)?;
        let pid = std::process::id();
        let mut created = Vec::new();
        let (dir, fresh) = if target.is_dir() {
            (target.join(format!(".feedlin-staging-{pid}")), false)
        } else {
            let name = target.file_name().ok_or_else(|| {
                CliError::Usage(format!(
                    "--out-dir {}: the folder has no name",
                    target.display()
                ))
            })?;
            let parent = match target.parent() {
                Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
                _ => PathBuf::from("."),
            };
            let mut missing = Vec::new();
            let mut p = parent.as_path();
            while !p.as_os_str().is_empty() && !p.exists() {
                missing.push(p.to_path_buf());
                p = p.parent().unwrap_or(Path::new(""));
            }
            std::fs::create_dir_all(&parent).map_err(|e| failed("create", &parent, e))?;
            missing.reverse();
            created = missing;
            let mut staged = OsString::from(".");
            staged.push(name);
            staged.push(format!(".tmp-{pid}"));
            (parent.join(staged), true)
        };
        let _ = std::fs::remove_dir_all(&dir);
        let s = Staging {
            target: target.to_path_buf(),
            dir,
            kind,
            fresh,
            created,
            done: false,
        };
        std::fs::create_dir(&s.dir).map_err(|e| failed("create", &s.dir, e))?;
        Ok(s)
    }

    /// Where the command writes its files.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Moves the written files into the target (replacing the previous run's files of this kind there).
    pub fn commit(mut self) -> Result<(), CliError> {
        if self.fresh {
            match std::fs::rename(&self.dir, &self.target) {
                Ok(()) => {
                    self.done = true;
                    return Ok(());
                }
                // Someone created the folder meanwhile: merge into it as into any existing folder.
                Err(_) if self.target.is_dir() => {}
                Err(e) => return Err(failed("create", &self.target, e)),
            }
        }
        check(&self.target, self.kind)?;
        let names = |dir: &Path| -> Result<Vec<OsString>, CliError> {
            let mut v: Vec<OsString> = std::fs::read_dir(dir)
                .map_err(|e| failed("read the folder", dir, e))?
                .flatten()
                .map(|e| e.file_name())
                .collect();
            v.sort();
            Ok(v)
        };
        let new = names(&self.dir)?;
        for n in &new {
            let t = self.target.join(n);
            if std::fs::symlink_metadata(&t).is_ok_and(|m| m.is_dir()) {
                return Err(CliError::Failed(format!(
                    "cannot write {}: a folder is in the way",
                    t.display()
                )));
            }
        }
        let old: Vec<OsString> = names(&self.target)?
            .into_iter()
            .filter(|n| {
                let own = n
                    .to_str()
                    .is_some_and(|s| !s.starts_with('.') && self.kind.owns(s));
                (own || new.contains(n))
                    && std::fs::symlink_metadata(self.target.join(n)).is_ok_and(|m| !m.is_dir())
            })
            .collect();
        let attic = self.dir.join(".replaced");
        std::fs::create_dir(&attic).map_err(|e| failed("create", &attic, e))?;
        let mv = |names: &[OsString], from: &Path, to: &Path| -> Result<(), (usize, CliError)> {
            for (k, n) in names.iter().enumerate() {
                std::fs::rename(from.join(n), to.join(n))
                    .map_err(|e| (k, failed("write", &to.join(n), e)))?;
            }
            Ok(())
        };
        if let Err((k, e)) = mv(&old, &self.target, &attic) {
            let _ = mv(&old[..k], &attic, &self.target);
            return Err(e);
        }
        if let Err((k, e)) = mv(&new, &self.dir, &self.target) {
            let _ = mv(&new[..k], &self.target, &self.dir);
            let _ = mv(&old, &attic, &self.target);
            return Err(e);
        }
        self.done = true;
        let _ = std::fs::remove_dir_all(&self.dir);
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.dir);
            for d in self.created.iter().rev() {
                let _ = std::fs::remove_dir(d);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_owns_exactly_the_files_its_command_writes() {
        for n in [
            "summary.json",
            "case1.csv",
            "case3_from_rest.svg",
            "case4.json",
            "comparison_from_rest.png",
        ] {
            assert!(Kind::Simulate.owns(n), "{n}");
        }
        for n in [
            "notes.txt",
            "case.csv",
            "casex.csv",
            "runs.csv",
            "case1.txt",
            "replay",
        ] {
            assert!(!Kind::Simulate.owns(n), "{n}");
        }
        for n in [
            "runs.csv",
            "run-000012.json",
            "histogram.png",
            "scatter.svg",
            "summary.json",
        ] {
            assert!(Kind::Campaign.owns(n), "{n}");
        }
        for n in [
            "case1.csv",
            "runs.txt",
            "run-1.csv",
            "histogram.pdf",
            "replay",
        ] {
            assert!(!Kind::Campaign.owns(n), "{n}");
        }
        assert!(Kind::Sweep.owns("sweep_case2_tau.csv") && Kind::Sweep.owns("flight_circle.svg"));
        assert!(!Kind::Sweep.owns("case1.csv"));
    }

    #[test]
    fn a_dropped_staging_leaves_nothing_and_a_commit_replaces_only_the_kinds_files() {
        let root = std::env::temp_dir().join(format!("feedlin-staging-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let target = root.join("a/b/out");
        {
            let s = Staging::new(&target, Kind::Campaign).unwrap();
            std::fs::write(s.dir().join("runs.csv"), "x").unwrap();
        }
        assert!(
            !root.join("a").exists(),
            "a failed run leaves no folder behind"
        );
        let s = Staging::new(&target, Kind::Campaign).unwrap();
        std::fs::write(s.dir().join("runs.csv"), "1").unwrap();
        std::fs::write(s.dir().join("run-000001.json"), "1").unwrap();
        s.commit().unwrap();
        std::fs::write(target.join("notes.txt"), "mine").unwrap();
        let s = Staging::new(&target, Kind::Campaign).unwrap();
        std::fs::write(s.dir().join("runs.csv"), "2").unwrap();
        std::fs::write(s.dir().join("run-000002.json"), "2").unwrap();
        s.commit().unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&target)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["notes.txt", "run-000002.json", "runs.csv"]);
        assert_eq!(
            std::fs::read_to_string(target.join("runs.csv")).unwrap(),
            "2"
        );
        std::fs::create_dir(target.join("summary.json")).unwrap();
        assert!(matches!(
            Staging::new(&target, Kind::Campaign),
            Err(CliError::Failed(_))
        ));
        let _ = std::fs::remove_dir_all(&root);
    }
}
