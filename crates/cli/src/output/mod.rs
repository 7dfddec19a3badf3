//! What `simulate` writes: the output folder, atomic file writes, CSV
//! tables, VTK files and PNG plots.

pub mod history;
pub mod plot;
pub mod vtk;

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// The output folder of a run.
#[derive(Debug, Clone)]
pub struct OutDir {
    /// Its path.
    pub root: PathBuf,
}

impl OutDir {
    /// Creates `root` (and its parents); refuses an existing non-empty
    /// folder unless `force`.
    pub fn prepare(root: &Path, force: bool) -> Result<Self> {
        if root.exists() {
            if !root.is_dir() {
                bail!("output path {} exists and is not a folder", root.display());
            }
            let non_empty = fs::read_dir(root)
                .with_context(|| format!("cannot read output folder {}", root.display()))?
                .next()
                .is_some();
            if non_empty && !force {
                bail!(
                    "output folder {} is not empty; pass --force to write into it (files of the same names are replaced)",
                    root.display()
                );
            }
        }
        fs::create_dir_all(root)
            .with_context(|| format!("cannot create output folder {}", root.display()))?;
        Ok(Self {
            root: root.to_path_buf(),
        })
    }

    /// A sub-folder (created).
    pub fn sub(&self, name: &str) -> Result<Self> {
        let root = self.root.join(name);
        fs::create_dir_all(&root)
            .with_context(|| format!("cannot create folder {}", root.display()))?;
        Ok(Self { root })
    }

    /// The path of `rel` in this folder.
    pub fn path(&self, rel: &str) -> PathBuf {
        self.root.join(rel)
    }

    /// Writes `rel` atomically. A table or VTK file holding a non-finite
    /// number is refused (nothing is written under its name).
    pub fn write(&self, rel: &str, bytes: &[u8]) -> Result<()> {
        let numeric = [".csv", ".vtu", ".pvd"].iter().any(|e| rel.ends_with(e));
        if numeric && let Some(bad) = non_finite_token(bytes) {
            bail!("{rel} would hold the non-finite number `{bad}`: the run overflowed");
        }
        atomic_write(&self.path(rel), bytes)
    }
}

/// The first `inf` or `NaN` token (as [`num`] and Rust print them) in a
/// table or VTK text, if any.
pub fn non_finite_token(bytes: &[u8]) -> Option<String> {
    let text = std::str::from_utf8(bytes).ok()?;
    text.split(|c: char| c == ',' || c.is_whitespace() || matches!(c, '<' | '>' | '"'))
        .find(|t| {
            matches!(
                t.trim_start_matches(['-', '+']),
                "inf" | "NaN" | "nan" | "infinity"
            )
        })
        .map(str::to_string)
}

/// The temporary sibling of `path` used while writing it: same folder,
/// hidden, ending in the same extension (so that writers that look at the
/// extension, like the PNG encoder, still work).
pub fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}{ext}", std::process::id()))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder,
/// flushed to disk, then renamed over `path`. Readers see the old file or
/// the whole new one, never a part.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic_with(path, |tmp| {
        let mut f = fs::File::create(tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        Ok(())
    })
}

/// Lets `write` produce a temporary file, then renames it to `path`; the
/// temporary is removed on failure.
pub fn atomic_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir)
            .with_context(|| format!("cannot create folder {}", dir.display()))?;
    }
    let tmp = temp_sibling(path);
    if let Err(e) = write(&tmp) {
        let _ = fs::remove_file(&tmp);
        return Err(e.context(format!("cannot write {}", path.display())));
    }
    fs::rename(&tmp, path).with_context(|| {
        let _ = fs::remove_file(&tmp);
        format!("cannot move {} to {}", tmp.display(), path.display())
    })
}

/// A CSV table built in memory, written at the end.
#[derive(Debug, Clone)]
pub struct Csv {
    text: String,
}

impl Csv {
    /// A table with this header line (`t,fx,fy,fz`).
    pub fn new(header: &str) -> Self {
        Self {
            text: format!("{header}\n"),
        }
    }
    /// Appends a row of already formatted fields.
    pub fn row(&mut self, fields: &[String]) {
        self.text.push_str(&fields.join(","));
        self.text.push('\n');
    }
    /// The text.
    pub fn as_str(&self) -> &str {
        &self.text
    }
}

/// A number for CSV and VTK: shortest round-trip form.
pub fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else {
        format!("{x:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_whole_files_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("hapticell-atomic-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let p = dir.join("sub/a.csv");
        atomic_write(&p, b"one\n").unwrap();
        atomic_write(&p, b"two\n").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "two\n");
        let names: Vec<_> = fs::read_dir(dir.join("sub"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1);
        // A failing writer leaves the old file and no temporary.
        let r = atomic_with(&p, |tmp| {
            fs::write(tmp, b"half")?;
            anyhow::bail!("boom")
        });
        assert!(r.is_err());
        assert_eq!(fs::read_to_string(&p).unwrap(), "two\n");
        assert_eq!(fs::read_dir(dir.join("sub")).unwrap().count(), 1);
        // A non-empty folder is refused without force.
        assert!(OutDir::prepare(&dir, false).is_err());
        assert!(OutDir::prepare(&dir, true).is_ok());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tables_with_non_finite_numbers_are_refused() {
        let dir = std::env::temp_dir().join(format!("hapticell-nonfinite-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let out = OutDir::prepare(&dir, false).unwrap();
        for bad in [
            "t,fx\n0,inf\n",
            "t,fx\n0,-inf\n",
            "t,fx\nNaN,1\n",
            "<D>1 2 NaN</D>",
        ] {
            let name = if bad.starts_with('<') {
                "r.vtu"
            } else {
                "a.csv"
            };
            assert!(out.write(name, bad.as_bytes()).is_err(), "{bad}");
            assert!(!dir.join(name).exists(), "{bad}: written under its name");
        }
        // Words that contain "inf" and finite numbers pass.
        out.write("a.csv", b"t,name\n1e300,info\n-1.5e-7,infusion\n")
            .unwrap();
        out.write("summary.json", b"{\"x\": \"inf\"}").unwrap();
        assert_eq!(num(f64::INFINITY), "inf");
        assert_eq!(
            non_finite_token(num(f64::NAN).as_bytes()).as_deref(),
            Some("NaN")
        );
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn numbers_round_trip() {
        for x in [0.0, 1.0, -1.5e-7, 0.1 + 0.2, f64::MAX, 5e-324] {
            assert_eq!(num(x).parse::<f64>().unwrap(), x);
        }
    }
}
