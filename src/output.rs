//! Writing outputs so that nothing existing is lost: every file robocap produces is written to
//! a temporary name beside it and renamed into place only when complete, so a failed or
//! interrupted command leaves either the old file or the new one, never half of one; and an
//! existing output is replaced only when the user said so (`--force`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The temporary name `path` is written under: same folder (so the rename is atomic), hidden,
/// with the process id (two commands writing the same output do not share it).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// A file being written under [`temp_path`]; [`commit`](Self::commit) renames it to its
/// destination, and dropping it uncommitted removes the temporary, so the destination's old
/// contents stay as they were.
#[derive(Debug)]
pub struct PendingFile {
    dest: PathBuf,
    tmp: PathBuf,
    file: Option<BufWriter<File>>,
}

impl PendingFile {
    /// Creates the temporary file for `dest` (the destination is not touched).
    pub fn create(dest: &Path) -> std::io::Result<PendingFile> {
        let tmp = temp_path(dest);
        let file = File::create(&tmp)?;
        Ok(PendingFile {
            dest: dest.to_owned(),
            tmp,
            file: Some(BufWriter::new(file)),
        })
    }

    /// The destination.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Flushes, syncs and renames the file to its destination.
    pub fn commit(mut self) -> std::io::Result<()> {
        let file = self.file.take().expect("not committed yet");
        let file = file.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&self.tmp, &self.dest)
    }
}

impl Write for PendingFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.as_mut().expect("not committed").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().expect("not committed").flush()
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` through a temporary name and a rename.
pub fn write_atomic(path: impl AsRef<Path>, bytes: impl AsRef<[u8]>) -> std::io::Result<()> {
    let mut f = PendingFile::create(path.as_ref())?;
    f.write_all(bytes.as_ref())?;
    f.commit()
}

/// An output that exists and may not be replaced ([`refuse_overwrite`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{} exists; pass --force to replace it (nothing was written)", path.display())]
pub struct OverwriteRefused {
    /// The first output found to exist.
    pub path: PathBuf,
}

/// Refuses to go on when any of `outputs` exists and `force` is not given; the error names
/// the first one and the flag.
pub fn refuse_overwrite<'a>(
    outputs: impl IntoIterator<Item = &'a Path>,
    force: bool,
) -> Result<(), OverwriteRefused> {
    if force {
        return Ok(());
    }
    match outputs.into_iter().find(|p| p.exists()) {
        Some(p) => Err(OverwriteRefused { path: p.to_owned() }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_uncommitted_file_leaves_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log.jsonl");
        std::fs::write(&p, "old\n").unwrap();
        {
            let mut f = PendingFile::create(&p).unwrap();
            f.write_all(b"half").unwrap();
        }
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old\n");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let mut f = PendingFile::create(&p).unwrap();
        f.write_all(b"new\n").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_atomic(&p, b"x").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"x");
    }

    #[test]
    fn existing_outputs_need_force() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.safetensors");
        assert!(refuse_overwrite([p.as_path()], false).is_ok());
        std::fs::write(&p, "").unwrap();
        let e = refuse_overwrite([p.as_path()], false).unwrap_err();
        assert_eq!(e.path, p);
        let e = e.to_string();
        assert!(e.contains("m.safetensors") && e.contains("--force"), "{e}");
        assert!(refuse_overwrite([p.as_path()], true).is_ok());
    }
}
