//! Atomic file writes: a file is either written completely or not replaced at all. Every file
//! the crate writes (motion, models, checkpoints, reports, videos) goes through here.

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Temporary files being written right now, for a signal handler to remove on SIGINT/SIGTERM.
static LIVE_TEMP_FILES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// A temporary file listed for [`remove_live_temp_files`] while this guard lives.
#[derive(Debug)]
pub struct TempRegistration(PathBuf);

impl TempRegistration {
    /// Lists `path` until the guard is dropped (after the file was persisted or removed).
    pub fn new(path: &Path) -> Self {
        if let Ok(mut live) = LIVE_TEMP_FILES.lock() {
            live.push(path.to_owned());
        }
        TempRegistration(path.to_owned())
    }
}

impl Drop for TempRegistration {
    fn drop(&mut self) {
        if let Ok(mut live) = LIVE_TEMP_FILES.lock() {
            if let Some(i) = live.iter().rposition(|p| *p == self.0) {
                live.swap_remove(i);
            }
        }
    }
}

/// Removes every temporary file being written (for a SIGINT/SIGTERM handler, which then exits).
/// Returns how many were removed.
pub fn remove_live_temp_files() -> usize {
    let live = match LIVE_TEMP_FILES.lock() {
        Ok(live) => live,
        Err(poisoned) => poisoned.into_inner(),
    };
    live.iter().filter(|p| fs::remove_file(p).is_ok()).count()
}

/// Why a file could not be written; any old file at `path` is unchanged.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot write: {source}")]
pub struct AtomicWriteError {
    /// File that was to be written.
    pub path: PathBuf,
    /// Underlying error (or what is wrong with the data).
    pub source: io::Error,
}

/// Writes a file so that it is either complete or not replaced at all.
///
/// `write` fills a temporary file in the same directory (buffered); after it succeeds, the
/// data is flushed and synced and the temporary file is renamed over `path`. If anything fails
/// the temporary file is removed and an old file at `path` keeps its content. An existing file's
/// permissions are kept; a new file gets the usual permissions for the user's umask.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<(), AtomicWriteError> {
    let fail = |source: io::Error| AtomicWriteError {
        path: path.to_owned(),
        source,
    };
    let Some(file_name) = path.file_name() else {
        return Err(fail(io::Error::new(
            io::ErrorKind::InvalidInput,
            "the path names no file",
        )));
    };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        let problem = if dir.exists() {
            "is not a directory"
        } else {
            "does not exist"
        };
        return Err(fail(io::Error::new(
            io::ErrorKind::NotFound,
            format!("directory {} {problem}", dir.display()),
        )));
    }

    // A dot prefix and .tmp suffix make a file left by a crash recognizable (and hidden).
    let mut prefix = std::ffi::OsString::from(".");
    prefix.push(file_name);
    prefix.push(".");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        // tempfile creates 0600 files; a written file should be as readable as any other.
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(dir).map_err(|e| {
        // tempfile appends the random temporary name, which only confuses the reader.
        let message = e.to_string();
        let cause = message.split(" at path ").next().unwrap_or(&message);
        fail(io::Error::new(
            e.kind(),
            format!("cannot create a file in {}: {cause}", dir.display()),
        ))
    })?;
    let _listed = TempRegistration::new(tmp.path());
    if let Ok(meta) = fs::metadata(path) {
        // Best effort: a failure here still leaves a correct file.
        let _ = tmp.as_file().set_permissions(meta.permissions());
    }

    {
        let mut buffered = BufWriter::with_capacity(1 << 16, tmp.as_file_mut());
        write(&mut buffered).map_err(fail)?;
        buffered.flush().map_err(fail)?;
    }
    tmp.as_file().sync_all().map_err(fail)?;
    tmp.persist(path).map_err(|e| fail(e.error))?;
    // Make the rename itself durable; not every platform or file system supports this.
    #[cfg(unix)]
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_text(path: &Path, text: &str) {
        fs::write(path, text).unwrap();
    }

    #[test]
    fn failed_write_keeps_old_file_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        write_text(&path, "old content");
        let err = write_atomically(&path, |w| {
            w.write_all(&[b'x'; 200_000])?;
            Err(io::Error::other("disk on fire"))
        })
        .unwrap_err();
        assert_eq!(err.path, path);
        assert!(err
            .to_string()
            .contains("out.json: cannot write: disk on fire"));
        assert_eq!(fs::read_to_string(&path).unwrap(), "old content");
        let names: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["out.json"]);

        write_atomically(&path, |w| w.write_all(b"new content")).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "new content");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);

        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            fs::set_permissions(&path, fs::Permissions::from_mode(0o640)).unwrap();
            write_atomically(&path, |w| w.write_all(b"again")).unwrap();
            let mode = fs::metadata(&path).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o640, "an existing file keeps its permissions");
        }
    }
}
