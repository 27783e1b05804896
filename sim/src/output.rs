//! The one safe way outputs are written (`score --out`, `convert --out`, MCAP files, caches, checkpoints,
//! recordings): atomically, never over anything but a regular file, and file names built from tokens kept inside
//! their folder.
//!
//! * [`write_atomic_with`]: a temp file beside the target (`.NAME.PID.THREAD.COUNTER.tmp`, created exclusively, so
//!   two threads or processes never share one), written, flushed and synced, then renamed over the target. A
//!   target that exists and is not a regular file (a device, FIFO, folder or symbolic link) is refused before
//!   anything is written. On any error the temp file is removed.
//! * [`link_atomic`]: a second name for an existing file (a hard link made under a temp name, then renamed).
//! * [`remove_stale_temps`]: temp files of runs that were killed (their process is gone) are removed.
//! * [`safe_file_name`]: a token turned into a file name that stays inside the output folder.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Longest file name built from a token (bytes, before the extension); longer names are cut and keep a hash.
pub const MAX_NAME_BYTES: usize = 160;

fn refuse(path: &Path, what: &str) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("{} is {what}, not a regular file: refusing to replace it", path.display()),
    )
}

/// Checks that `path` may be replaced: it does not exist, or it is a regular file (a symbolic link is refused
/// even when it points to one: renaming over it would replace the link).
pub fn check_replaceable(path: &Path) -> std::io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_file() => Ok(()),
        Ok(m) => Err(refuse(path, crate::limits::file_kind(&m))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// The folder `path` is written in (`.` for a bare file name).
fn parent_of(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

const TEMP_SUFFIX: &str = ".tmp";

/// A temp name unique to this process, thread and call, beside `path`.
fn temp_path(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let name = truncate_bytes(&name, MAX_NAME_BYTES);
    let thread: String = format!("{:?}", std::thread::current().id()).chars().filter(|c| c.is_ascii_digit()).collect();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    parent_of(path).join(format!(".{name}.{}.{thread}.{n}{TEMP_SUFFIX}", std::process::id()))
}

fn truncate_bytes(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// Writes `path` atomically from `write` (given a buffered writer on the temp file). See the module docs.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    write_atomic_impl(path, write, true)
}

/// [`write_atomic`] without flushing the file to disk before the rename (no `fsync`): for cache entries, which
/// are checked when read (after a crash an entry may be empty or cut short, and is then a miss), so that storing
/// thousands of them does not wait on the disk thousands of times. Readers still see the old file or the whole
/// new one.
pub fn write_atomic_unsynced(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    write_atomic_impl(path, |w| w.write_all(contents), false)
}

fn write_atomic_impl(
    path: &Path,
    write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
    sync: bool,
) -> std::io::Result<()> {
    check_replaceable(path)?;
    let tmp = temp_path(path);
    let file = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp)?;
    let result = (|| {
        let mut w = std::io::BufWriter::new(file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        if sync {
            file.sync_all()?;
        }
        // Checked again just before the rename: the target may have been replaced meanwhile.
        check_replaceable(path)?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Makes `path` a second name (a hard link) of the existing file `existing`, atomically: a hard link under a temp
/// name beside `path`, renamed over it, so that a reader of `path` sees the old file or `existing`, never a half.
/// A `path` that exists and is not a regular file is refused ([`check_replaceable`]); on any error the temp
/// name is removed. Fails where the file system has no hard links (the caller then does without).
pub fn link_atomic(existing: &Path, path: &Path) -> std::io::Result<()> {
    check_replaceable(path)?;
    let tmp = temp_path(path);
    std::fs::hard_link(existing, &tmp)?;
    let result = check_replaceable(path).and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `contents` to `path` atomically.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |w| w.write_all(contents))
}

/// Checks, before a long run, that `path` can be written later: replaceable (see [`check_replaceable`]) and its
/// folder exists and takes a new file (a probe temp file is created and removed). Stale temp files of `path`
/// left by killed runs are removed on the way.
pub fn check_writable(path: &Path) -> std::io::Result<()> {
    check_replaceable(path)?;
    let dir = parent_of(path);
    if !dir.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("folder {} does not exist", dir.display()),
        ));
    }
    let probe = temp_path(path);
    std::fs::OpenOptions::new().write(true).create_new(true).open(&probe)?;
    let _ = std::fs::remove_file(&probe);
    remove_stale_temps(dir, path.file_name().map(|n| n.to_string_lossy().into_owned()).as_deref());
    Ok(())
}

/// Removes this module's temp files in `dir` (of the target named `target`, or of any target) whose process is no
/// longer running. Linux only (it asks `/proc`); elsewhere nothing is removed. Returns how many were removed.
pub fn remove_stale_temps(dir: &Path, target: Option<&str>) -> usize {
    if !Path::new("/proc/self").exists() {
        return 0;
    }
    let Ok(rd) = std::fs::read_dir(dir) else { return 0 };
    let mut removed = 0;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(inner) = name.strip_prefix('.').and_then(|n| n.strip_suffix(TEMP_SUFFIX)) else { continue };
        // inner = NAME.PID.THREAD.COUNTER
        let parts: Vec<&str> = inner.rsplitn(4, '.').collect();
        let [counter, thread, pid, stem] = parts[..] else { continue };
        let numeric = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
        if !(numeric(counter) && numeric(thread) && numeric(pid)) {
            continue;
        }
        if target.is_some_and(|t| truncate_bytes(t, MAX_NAME_BYTES) != stem) {
            continue;
        }
        let alive =
            pid.parse::<u32>().is_ok_and(|p| p == std::process::id() || Path::new(&format!("/proc/{p}")).exists());
        if !alive && e.file_type().is_ok_and(|t| t.is_file()) && std::fs::remove_file(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// A file name for `token` (plus `ext`, e.g. `.json`) that stays inside its folder: path separators, NUL and other
/// control characters become `_`, a leading `.` becomes `_` (no hidden files, no `..`), an empty token is refused,
/// and names longer than [`MAX_NAME_BYTES`] are cut and end in a hash of the whole token so they stay distinct.
pub fn safe_file_name(token: &str, ext: &str) -> Result<String, NameError> {
    if token.is_empty() {
        return Err(NameError::Empty);
    }
    let mut name: String =
        token.chars().map(|c| if c == '/' || c == '\\' || c == ':' || c.is_control() { '_' } else { c }).collect();
    if name.starts_with('.') {
        name.replace_range(0..1, "_");
    }
    if name.len() > MAX_NAME_BYTES {
        // FNV-1a over the whole token: the cut names of two long tokens sharing a prefix stay apart.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in token.bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
        name = format!("{}~{h:016x}", truncate_bytes(&name, MAX_NAME_BYTES - 17));
    }
    Ok(format!("{name}{ext}"))
}

/// Why a token gives no file name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    #[error("empty token: no file name")]
    Empty,
    #[error("token `{0}` gives no safe file name")]
    Unsafe(String),
}

/// `dir/NAME` for a token, checked to be a plain name directly inside `dir`.
pub fn path_in(dir: &Path, token: &str, ext: &str) -> Result<PathBuf, NameError> {
    let name = safe_file_name(token, ext)?;
    let mut comps = Path::new(&name).components();
    match (comps.next(), comps.next()) {
        (Some(std::path::Component::Normal(_)), None) => Ok(dir.join(name)),
        _ => Err(NameError::Unsafe(crate::limits::clip(token))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("s2sim-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn tokens_become_names_inside_the_folder() {
        let d = Path::new("/out");
        for t in ["../../x", "/etc/passwd", "a/b", "..", ".", "a\0b", "c:\\x", "o/../../y"] {
            let p = path_in(d, t, ".json").unwrap();
            assert_eq!(p.parent(), Some(d), "{t:?} -> {}", p.display());
            assert!(!p.file_name().unwrap().to_string_lossy().starts_with('.'), "{t:?}");
        }
        assert!(path_in(d, "", ".json").is_err());
        assert_eq!(safe_file_name("av2_7fab2350_t01p5", ".json").unwrap(), "av2_7fab2350_t01p5.json");
        let (a, b) = ("x".repeat(300), format!("{}y", "x".repeat(299)));
        let (na, nb) = (safe_file_name(&a, ".json").unwrap(), safe_file_name(&b, ".json").unwrap());
        assert!(na.len() <= MAX_NAME_BYTES + 5 && na != nb, "{na} {nb}");
        let multibyte = safe_file_name(&"é".repeat(200), "").unwrap();
        assert!(multibyte.len() <= MAX_NAME_BYTES);
    }

    #[cfg(unix)]
    #[test]
    fn a_link_names_the_file_it_was_made_from_and_replaces_only_regular_files() {
        use std::os::unix::fs::MetadataExt;
        let d = tmp("link");
        let (a, b, name) = (d.join("a"), d.join("b"), d.join("name"));
        std::fs::write(&a, b"first").unwrap();
        std::fs::write(&b, b"second").unwrap();
        link_atomic(&a, &name).unwrap();
        assert_eq!(std::fs::read(&name).unwrap(), b"first");
        // Made again to another file: the name now shows that file, whole.
        link_atomic(&b, &name).unwrap();
        assert_eq!(std::fs::read(&name).unwrap(), b"second");
        assert_eq!(std::fs::metadata(&name).unwrap().ino(), std::fs::metadata(&b).unwrap().ino());
        // A folder or a symbolic link in the name's place is refused and left as it was.
        let dir = d.join("dir");
        std::fs::create_dir(&dir).unwrap();
        assert!(link_atomic(&a, &dir).is_err());
        assert!(dir.is_dir());
        let sym = d.join("sym");
        std::os::unix::fs::symlink(&b, &sym).unwrap();
        assert!(link_atomic(&a, &sym).is_err());
        assert!(std::fs::symlink_metadata(&sym).unwrap().file_type().is_symlink());
        // A missing file: an error, no temp name left behind.
        assert!(link_atomic(&d.join("missing"), &d.join("other")).is_err());
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().map(|e| e.file_name()).collect();
        assert_eq!(left.len(), 5, "{left:?}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[cfg(unix)]
    #[test]
    fn only_regular_files_are_replaced_and_temps_do_not_stay() {
        let d = tmp("replace");
        let f = d.join("a.csv");
        write_atomic(&f, b"one").unwrap();
        write_atomic(&f, b"two").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        // Unsynced: the same replacement and the same refusals (checked below for the synced writer).
        let g = d.join("g.bin");
        write_atomic_unsynced(&g, b"one").unwrap();
        write_atomic_unsynced(&g, b"three").unwrap();
        assert_eq!(std::fs::read(&g).unwrap(), b"three");
        assert!(write_atomic_unsynced(Path::new("/dev/null"), b"x").is_err());
        std::fs::remove_file(&g).unwrap();
        std::os::unix::fs::symlink(&f, d.join("link.csv")).unwrap();
        let e = write_atomic(&d.join("link.csv"), b"x").unwrap_err();
        assert!(e.to_string().contains("a symbolic link"), "{e}");
        std::fs::create_dir(d.join("dir.csv")).unwrap();
        assert!(write_atomic(&d.join("dir.csv"), b"x").unwrap_err().to_string().contains("a folder"));
        let e = write_atomic(Path::new("/dev/null"), b"x").unwrap_err();
        assert!(e.to_string().contains("a device"), "{e}");
        // A failing writer leaves no temp file.
        let e = write_atomic_with(&f, |_| Err(std::io::Error::other("boom"))).unwrap_err();
        assert_eq!(e.to_string(), "boom");
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        // A stale temp of a dead process goes; one of a live process stays.
        let stale = d.join(".a.csv.999999999.1.0.tmp");
        let live = d.join(format!(".a.csv.{}.1.0.tmp", std::process::id()));
        std::fs::write(&stale, b"").unwrap();
        std::fs::write(&live, b"").unwrap();
        check_writable(&f).unwrap();
        assert!(!stale.exists() && live.exists());
        std::fs::remove_file(&live).unwrap();
        let names: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().map(|e| e.file_name()).collect();
        assert_eq!(names.len(), 3, "{names:?}");
        // Many threads writing one file: unique temp names, every write succeeds.
        std::thread::scope(|s| {
            for k in 0..8 {
                let f = &f;
                s.spawn(move || write_atomic(f, format!("{k}").as_bytes()).unwrap());
            }
        });
        std::fs::remove_dir_all(&d).unwrap();
    }
}
