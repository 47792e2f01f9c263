//! The one way samosa reads a whole input file (a configuration, prompts, a
//! candidate stream, an annotation, motion-predictor weights): with a cap on
//! its size, checked against what the path is.
//!
//! A regular file larger than the cap is refused before it is read; a
//! folder is refused; a character device or a FIFO (`/dev/zero`, a pipe from
//! `<(…)`) is read, but never past the cap, so no input makes the process
//! read until memory runs out. Errors are `std::io::Error`s whose message
//! says what was wrong, for each caller to name the file.
//!
//! Outputs are written the other way round: under a temporary name, renamed
//! into place when complete ([`PartialFile`], [`write_atomic`]).

#![deny(missing_docs)]
#![forbid(unsafe_code)]

use std::fs::File;
use std::io::{Error, ErrorKind, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// What the path is, in words, for a file that is neither regular nor a folder.
fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a pipe";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    let _ = meta;
    "not a regular file"
}

fn too_large(limit: u64, what: &str) -> Error {
    Error::new(
        ErrorKind::InvalidData,
        format!(
            "{what} larger than the {} this input may have",
            size_text(limit)
        ),
    )
}

/// `n` bytes as a short text (`64 MiB`, `512 KiB`, `100 bytes`).
pub fn size_text(n: u64) -> String {
    if n >= 1 << 30 && n.is_multiple_of(1 << 30) {
        format!("{} GiB", n >> 30)
    } else if n >= 1 << 20 && n.is_multiple_of(1 << 20) {
        format!("{} MiB", n >> 20)
    } else if n >= 1 << 10 && n.is_multiple_of(1 << 10) {
        format!("{} KiB", n >> 10)
    } else {
        format!("{n} bytes")
    }
}

/// The most characters of a user's value an error message repeats.
pub const MAX_SHOWN_CHARS: usize = 64;

/// A value from the user's input as an error message shows it: quoted and
/// escaped (`"1,2,x"`), and cut to [`MAX_SHOWN_CHARS`] characters with its
/// length said, so that a megabyte of garbage makes a one-line message.
pub fn quoted(value: &str) -> String {
    let chars = value.chars().count();
    if chars <= MAX_SHOWN_CHARS {
        return format!("{value:?}");
    }
    let head: String = value.chars().take(MAX_SHOWN_CHARS).collect();
    format!("{head:?}… ({chars} characters)")
}

/// The bytes of `path`, at most `limit` of them (see the crate's doc).
pub fn read_bytes(path: &Path, limit: u64) -> Result<Vec<u8>, Error> {
    let meta = std::fs::metadata(path)?;
    if meta.is_dir() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            "is a folder, not a file",
        ));
    }
    let file = std::fs::File::open(path)?;
    if meta.is_file() {
        if meta.len() > limit {
            return Err(too_large(limit, &format!("is {},", size_text(meta.len()))));
        }
        let mut out = Vec::with_capacity(meta.len() as usize);
        file.take(limit + 1).read_to_end(&mut out)?;
        if out.len() as u64 > limit {
            return Err(too_large(limit, "grew while being read,"));
        }
        return Ok(out);
    }
    let mut out = Vec::new();
    file.take(limit + 1).read_to_end(&mut out)?;
    if out.len() as u64 > limit {
        return Err(too_large(
            limit,
            &format!("is {} that gives more bytes,", kind_of(&meta)),
        ));
    }
    Ok(out)
}

/// The text of `path` (UTF-8), at most `limit` bytes of it.
pub fn read_text(path: &Path, limit: u64) -> Result<String, Error> {
    String::from_utf8(read_bytes(path, limit)?).map_err(|e| {
        Error::new(
            ErrorKind::InvalidData,
            format!(
                "is not UTF-8 text (byte {} is not valid UTF-8)",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// An output file written under a temporary name beside it
/// (`boxes.txt.partial`) and renamed onto its path by [`PartialFile::commit`]:
/// a run that fails before it has anything to keep leaves an existing file
/// as it was, never empty. Dropped without a commit, the temporary file is
/// removed.
pub struct PartialFile {
    path: PathBuf,
    temp: PathBuf,
    file: Option<File>,
}

impl PartialFile {
    /// The temporary name of `path`: `NAME.partial` in the same folder (the
    /// same file system, so the rename is atomic).
    pub fn temp_path(path: &Path) -> PathBuf {
        let mut name = path
            .file_name()
            .map(|n| n.to_os_string())
            .unwrap_or_default();
        name.push(".partial");
        path.with_file_name(name)
    }

    /// Creates (or truncates) the temporary file of `path`.
    pub fn create(path: &Path) -> Result<Self, Error> {
        let temp = Self::temp_path(path);
        let file = File::create(&temp)?;
        Ok(Self {
            path: path.to_path_buf(),
            temp,
            file: Some(file),
        })
    }

    /// The path the file will have once committed.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn file(&mut self) -> &mut File {
        self.file.as_mut().expect("open until committed")
    }

    /// Syncs the file and renames it onto its path (replacing what was there).
    pub fn commit(mut self) -> Result<(), Error> {
        let file = self.file.take().expect("open until committed");
        file.sync_all()?;
        drop(file);
        std::fs::rename(&self.temp, &self.path)
    }
}

impl Drop for PartialFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

impl Write for PartialFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file().flush()
    }
}

impl Seek for PartialFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.file().seek(pos)
    }
}

/// Writes `bytes` to `path` through a [`PartialFile`]: the file is either
/// its old self or complete, never cut short.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let mut f = PartialFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_under_the_cap_is_read_whole() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.toml");
        std::fs::write(&p, "x = 1\n").unwrap();
        assert_eq!(read_text(&p, 6).unwrap(), "x = 1\n");
        let e = read_text(&p, 5).unwrap_err().to_string();
        assert_eq!(e, "is 6 bytes, larger than the 5 bytes this input may have");
    }

    #[test]
    fn a_folder_and_a_missing_file_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(
            read_bytes(dir.path(), 10).unwrap_err().to_string(),
            "is a folder, not a file"
        );
        let e = read_bytes(&dir.path().join("none"), 10).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::NotFound);
    }

    #[cfg(unix)]
    #[test]
    fn an_endless_device_stops_at_the_cap() {
        let e = read_bytes(Path::new("/dev/zero"), 1 << 20)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "is a character device that gives more bytes, larger than the 1 MiB this input may have"
        );
        assert_eq!(read_bytes(Path::new("/dev/null"), 10).unwrap(), b"");
    }

    #[test]
    fn text_must_be_utf8() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.txt");
        std::fs::write(&p, b"ok\xff").unwrap();
        assert_eq!(
            read_text(&p, 100).unwrap_err().to_string(),
            "is not UTF-8 text (byte 2 is not valid UTF-8)"
        );
    }

    #[test]
    fn long_values_are_cut_in_messages() {
        assert_eq!(quoted("1,2,x"), "\"1,2,x\"");
        let long = "9".repeat(300);
        let q = quoted(&long);
        assert_eq!(q, format!("{:?}… (300 characters)", "9".repeat(64)));
        assert_eq!(
            quoted(&"\0".repeat(65536)).len(),
            64 * 2 + 2 + " (65536 characters)".len() + 3
        );
    }

    #[test]
    fn a_partial_file_replaces_the_old_one_only_when_committed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("boxes.txt");
        std::fs::write(&p, "old\n").unwrap();
        {
            let mut f = PartialFile::create(&p).unwrap();
            f.write_all(b"new").unwrap();
            assert!(dir.path().join("boxes.txt.partial").exists());
        } // dropped: a failed run
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old\n");
        assert!(!dir.path().join("boxes.txt.partial").exists());
        let mut f = PartialFile::create(&p).unwrap();
        f.write_all(b"new\n").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        write_atomic(&p, b"whole\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "whole\n");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn sizes_read_as_units() {
        assert_eq!(size_text(64 << 20), "64 MiB");
        assert_eq!(size_text(3 << 30), "3 GiB");
        assert_eq!(size_text(1536), "1536 bytes");
        assert_eq!(size_text(2048), "2 KiB");
    }
}
