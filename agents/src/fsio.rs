//! Atomic file writes: a reader (or a run resumed after a kill) sees the old file or the new
//! one, never half of one.
//!
//! The bytes go to a temporary file in the target's folder, which is synced (`fsync`),
//! renamed over the target, and then the folder is synced too, so that the rename itself is
//! durable. The file gets the permissions a plain `File::create` gives (0o666 less the umask),
//! not a temporary file's 0o600.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A write that failed: the file it was about and the I/O error.
#[derive(Debug, thiserror::Error)]
#[error("writing {}: {error}", path.display())]
pub struct WriteError {
    /// The file being written (the temporary's name for [`write_atomic_via`]'s temporary).
    pub path: PathBuf,
    /// What failed.
    pub error: io::Error,
}

fn fail(path: &Path) -> impl FnOnce(io::Error) -> WriteError + '_ {
    move |error| WriteError {
        path: path.to_path_buf(),
        error,
    }
}

/// The folder a file lives in ("." for a bare file name).
fn folder(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Writes `bytes` to `path` atomically (module docs), through a uniquely named hidden
/// temporary file beside it (`.NAME.XXXXXX.tmp`), so that concurrent writers of one path do
/// not collide. The folder must exist. On error the temporary file is removed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let dir = folder(path);
    let name = path
        .file_name()
        .ok_or_else(|| fail(path)(io::Error::other("not a file path")))?;
    let prefix = format!(".{}.", name.to_string_lossy());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(dir).map_err(fail(path))?;
    tmp.write_all(bytes)
        .and_then(|()| tmp.as_file().sync_all())
        .map_err(fail(path))?;
    tmp.persist(path).map_err(|e| fail(path)(e.error))?;
    sync_dir(dir)
}

/// Writes `bytes` to `path` atomically (module docs) through the temporary file `tmp`, for
/// formats whose readers recognise an interrupted write by the temporary's fixed name (a
/// dataset's `.manifest.json.partial`). `tmp` must be in `path`'s folder. Errors of the
/// temporary name it; the temporary is left behind on error (the caller removes it).
pub fn write_atomic_via(tmp: &Path, path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let mut f = File::create(tmp).map_err(fail(tmp))?;
    f.write_all(bytes)
        .and_then(|()| f.sync_all())
        .map_err(fail(tmp))?;
    drop(f);
    std::fs::rename(tmp, path).map_err(fail(path))?;
    sync_dir(folder(path))
}

/// `fsync` of a folder, so that a rename in it is durable. A no-op off Unix.
pub fn sync_dir(dir: &Path) -> Result<(), WriteError> {
    #[cfg(unix)]
    File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(fail(dir))?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn writes_and_replaces_leaving_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        assert_eq!(names(dir.path()), ["a.json"]);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            let plain = dir.path().join("plain");
            std::fs::write(&plain, b"").unwrap();
            let want = std::fs::metadata(&plain).unwrap().permissions().mode();
            assert_eq!(
                mode & 0o777,
                want & 0o777,
                "the permissions of File::create"
            );
        }
    }

    #[test]
    fn a_missing_folder_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing/dir/a.json");
        let e = write_atomic(&path, b"x").unwrap_err();
        assert_eq!(e.path, path);
        assert!(e.to_string().contains("missing/dir/a.json"), "{e}");
        assert_eq!(names(dir.path()), Vec::<String>::new());
    }

    #[test]
    fn via_a_fixed_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let (tmp, path) = (dir.path().join(".m.partial"), dir.path().join("m"));
        write_atomic_via(&tmp, &path, b"x").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"x");
        assert_eq!(names(dir.path()), ["m"]);
        // The temporary's name taken by a folder: an error naming the temporary.
        std::fs::create_dir(&tmp).unwrap();
        let e = write_atomic_via(&tmp, &path, b"y").unwrap_err();
        assert!(e.to_string().contains(".m.partial"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"x");
    }
}
