//! The one way samosa reads a whole input file (a configuration, prompts, a
//! candidate stream, an annotation, motion-predictor weights): with a cap on
//! its size, checked against what the path is.
//!
//! A regular file larger than the cap is refused before it is read; a
//! folder is refused; a character device or a FIFO (`/dev/zero`, a pipe from
//! `<(…)`) is read, but never past the cap, so no input makes the process
//! read until memory runs out. Errors are `std::io::Error`s whose message
//! says what was wrong, for each caller to name the file.

#![deny(missing_docs)]
#![forbid(unsafe_code)]

use std::io::{Error, ErrorKind, Read};
use std::path::Path;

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
    fn sizes_read_as_units() {
        assert_eq!(size_text(64 << 20), "64 MiB");
        assert_eq!(size_text(3 << 30), "3 GiB");
        assert_eq!(size_text(1536), "1536 bytes");
        assert_eq!(size_text(2048), "2 KiB");
    }
}
