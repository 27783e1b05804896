//! Input size limits, so that memory and time stay bounded on any input: a hostile or broken file gets an error
//! naming it, never an abort or a hang.
//!
//! * **File size** ([`max_file_bytes`]): every scene, MCAP, CommonRoad XML, AV2 map and cache file is checked
//!   against it *before* it is read (file metadata, then a read bounded to the limit, so a link to `/dev/zero` or a
//!   growing file cannot run away). Default 256 MiB; `S2SIM_MAX_FILE_MB` or the CLI's `--max-file-mb` change it.
//! * **Per scene** (fixed, far above anything recorded): [`MAX_POLYGON_VERTICES`], [`MAX_AGENTS_PER_FRAME`],
//!   [`MAX_STRING_BYTES`] for ids and tokens, and [`MAX_ERROR_VALUE_CHARS`] for quoting an offending value in an
//!   error.
//!
//! Only regular files are read: a FIFO, socket or device named `*.json` is an error, not a blocked read.

use std::io::Read;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// Default file size limit, MiB.
pub const DEFAULT_MAX_FILE_MB: u64 = 256;
/// Vertices of one polygon (lane, roadblock, drivable area).
pub const MAX_POLYGON_VERTICES: usize = 2_000_000;
/// Boxes in one agent frame.
pub const MAX_AGENTS_PER_FRAME: usize = 10_000;
/// Bytes of one id, token or name.
pub const MAX_STRING_BYTES: usize = 4096;
/// Characters of an offending value quoted in an error message.
pub const MAX_ERROR_VALUE_CHARS: usize = 200;
/// Characters of a whole error message built around quoted values.
pub const MAX_ERROR_MESSAGE_CHARS: usize = 1200;

/// 0 = not set yet (read `S2SIM_MAX_FILE_MB` on first use).
static MAX_FILE_BYTES: AtomicU64 = AtomicU64::new(0);

/// Sets the file size limit (MiB; 0 is taken as 1 byte, i.e. every non-empty file is refused).
pub fn set_max_file_mb(mb: u64) {
    MAX_FILE_BYTES.store(mb.saturating_mul(1 << 20).max(1), Ordering::Relaxed);
}

/// The file size limit in bytes: what [`set_max_file_mb`] set, else `S2SIM_MAX_FILE_MB`, else the default.
pub fn max_file_bytes() -> u64 {
    let v = MAX_FILE_BYTES.load(Ordering::Relaxed);
    if v != 0 {
        return v;
    }
    let mb = std::env::var("S2SIM_MAX_FILE_MB")
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok())
        .unwrap_or(DEFAULT_MAX_FILE_MB);
    set_max_file_mb(mb);
    MAX_FILE_BYTES.load(Ordering::Relaxed)
}

fn mb(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
}

/// Why a file was not read (without the path: callers name it).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReadError {
    /// The operating system's error.
    #[error("cannot read: {0}")]
    Io(String),
    /// A folder, FIFO, device, socket or link ([`file_kind`]).
    #[error("cannot read: not a regular file ({0})")]
    NotAFile(&'static str),
    #[error("file is {}, over the size limit of {} (raise it with --max-file-mb or S2SIM_MAX_FILE_MB)", mb(*size_bytes), mb(*limit_bytes))]
    TooLarge { size_bytes: u64, limit_bytes: u64 },
    #[error("file grew past the size limit of {} while being read", mb(*limit_bytes))]
    Grew { limit_bytes: u64 },
}

/// Reads a whole regular file of at most [`max_file_bytes`]. Errors say why: not a regular file, over the limit,
/// or the I/O error.
pub fn read_file(path: &Path) -> Result<Vec<u8>, ReadError> {
    let limit = max_file_bytes();
    let io = |e: std::io::Error| ReadError::Io(e.to_string());
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(ReadError::NotAFile(file_kind(&meta)));
    }
    if meta.len() > limit {
        return Err(ReadError::TooLarge { size_bytes: meta.len(), limit_bytes: limit });
    }
    let file = std::fs::File::open(path).map_err(io)?;
    read_opened(file, limit)
}

/// [`read_file`] for a file s2sim wrote itself (a cache entry): opened without following a symbolic link and
/// without blocking (so a FIFO put in its place is refused, not waited on), then checked as [`read_file`] checks,
/// with one metadata call fewer. A symbolic link in its place is an error.
pub fn read_own_file(path: &Path) -> Result<Vec<u8>, ReadError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
            .open(path)
            .map_err(|e| ReadError::Io(e.to_string()))?;
        read_opened(file, max_file_bytes())
    }
    #[cfg(not(unix))]
    read_file(path)
}

/// The bytes of an opened file: checked to be a regular file within `limit` after opening (it may have been
/// swapped since a metadata call), read in one call of its size where it has not changed, and bounded anyway.
fn read_opened(file: std::fs::File, limit: u64) -> Result<Vec<u8>, ReadError> {
    let io = |e: std::io::Error| ReadError::Io(e.to_string());
    let opened = file.metadata().map_err(io)?;
    if !opened.is_file() {
        return Err(ReadError::NotAFile(file_kind(&opened)));
    }
    if opened.len() > limit {
        return Err(ReadError::TooLarge { size_bytes: opened.len(), limit_bytes: limit });
    }
    // The size just checked (≤ limit) is what the file holds unless it changes meanwhile: read that much into a
    // buffer of its size (one read call instead of doubling reads from 8 KiB), then whatever follows, bounded.
    let expected = opened.len() as usize;
    let mut buf = vec![0u8; expected];
    let mut filled = 0;
    let mut reader = &file;
    while filled < expected {
        match reader.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io(e)),
        }
    }
    buf.truncate(filled);
    reader.take(limit + 1 - filled as u64).read_to_end(&mut buf).map_err(io)?;
    if buf.len() as u64 > limit {
        return Err(ReadError::Grew { limit_bytes: limit });
    }
    Ok(buf)
}

/// What a non-regular file is, in words.
pub fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    file_type_kind(meta.file_type())
}

/// What a non-regular file is, in words, from its type alone (a folder entry's type needs no metadata call).
pub fn file_type_kind(t: std::fs::FileType) -> &'static str {
    if t.is_dir() {
        return "a folder";
    }
    if t.is_symlink() {
        return "a symbolic link";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
    }
    "not a regular file"
}

/// `s` cut to [`MAX_ERROR_VALUE_CHARS`] characters (with an ellipsis and the full length when cut), for quoting
/// user values in error messages.
pub fn clip(s: &str) -> String {
    let mut it = s.char_indices();
    match it.nth(MAX_ERROR_VALUE_CHARS) {
        None => s.to_string(),
        Some((end, _)) => format!("{}… ({} bytes)", &s[..end], s.len()),
    }
}

/// An error message with every backtick-quoted value cut to [`MAX_ERROR_VALUE_CHARS`] characters, the text around
/// them to 1000 and the whole to [`MAX_ERROR_MESSAGE_CHARS`], so that an error cell stays short whatever the input
/// held.
pub fn clip_quoted(s: &str) -> String {
    if s.len() <= 2 * MAX_ERROR_VALUE_CHARS {
        return s.to_string();
    }
    let mut out = String::new();
    for (k, part) in s.split('`').enumerate() {
        if k > 0 {
            out.push('`');
        }
        if k % 2 == 1 {
            out.push_str(&clip(part));
        } else {
            match part.char_indices().nth(1000) {
                None => out.push_str(part),
                Some((end, _)) => {
                    out.push_str(&part[..end]);
                    out.push('…');
                }
            }
        }
    }
    // Values holding backticks of their own make many segments: cap the whole message too.
    match out.char_indices().nth(MAX_ERROR_MESSAGE_CHARS) {
        None => out,
        Some((end, _)) => format!("{}… ({} bytes)", &out[..end], s.len()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_cuts_long_values_on_char_boundaries() {
        assert_eq!(clip("short"), "short");
        let long = "é".repeat(1000);
        let c = clip(&long);
        assert!(c.starts_with(&"é".repeat(MAX_ERROR_VALUE_CHARS)) && c.ends_with("(2000 bytes)"), "{c}");
        let msg = format!("unknown variant `{}`, expected `vehicle`", "x".repeat(3_000_000));
        let c = clip_quoted(&msg);
        assert!(c.len() < 400 && c.starts_with("unknown variant `xxx") && c.ends_with("expected `vehicle`"), "{c}");
    }

    #[cfg(unix)]
    #[test]
    fn devices_and_folders_are_refused_before_reading() {
        let e = read_file(Path::new("/dev/zero")).unwrap_err();
        assert_eq!(e, ReadError::NotAFile("a device"));
        assert!(e.to_string().contains("not a regular file (a device)"), "{e}");
        let e = read_file(Path::new("/")).unwrap_err();
        assert!(e.to_string().contains("a folder"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn own_files_are_read_whole_and_links_fifos_and_folders_refused_without_blocking() {
        let d = std::env::temp_dir().join(format!("s2sim-limits-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        // Whole, for sizes around the first read's and empty.
        for n in [0usize, 1, 8191, 8192, 8193, 100_000] {
            let f = d.join(format!("f{n}"));
            let bytes: Vec<u8> = (0..n).map(|i| (i % 251) as u8).collect();
            std::fs::write(&f, &bytes).unwrap();
            assert_eq!(read_own_file(&f).unwrap(), bytes, "{n}");
            assert_eq!(read_file(&f).unwrap(), bytes, "{n}");
        }
        // A symbolic link in its place (even to a regular file) is refused; so are a folder and a FIFO (at once:
        // opening a FIFO to read would otherwise wait for a writer).
        let link = d.join("link");
        std::os::unix::fs::symlink(d.join("f1"), &link).unwrap();
        assert!(matches!(read_own_file(&link), Err(ReadError::Io(_))));
        assert_eq!(read_own_file(&d), Err(ReadError::NotAFile("a folder")));
        let fifo = d.join("fifo");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        assert_eq!(read_own_file(&fifo), Err(ReadError::NotAFile("a FIFO")));
        let _ = std::fs::remove_dir_all(&d);
    }
}
