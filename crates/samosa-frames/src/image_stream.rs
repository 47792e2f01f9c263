//! Frames arriving as a stream of encoded images, one after another: JPEG or PNG,
//! as `ffmpeg -i rtsp://… -f image2pipe -c:v mjpeg -` (or `-c:v png`) writes them
//! to a pipe, or a camera tool's MJPEG output. Each image is split off the byte
//! stream by its own structure, never by a declared size: a JPEG by its marker
//! segments (a thumbnail inside an APP segment is skipped whole) up to its
//! end-of-image marker, a PNG by its chunks up to `IEND`. Each is decoded and
//! delivered as soon as it has arrived, so memory holds one image; an image
//! larger than [`MAX_STREAM_IMAGE_BYTES`] is refused as it grows.

use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use image::RgbImage;

use crate::{decode_image, Frame, FrameError, FrameSource};

/// The largest encoded image a stream may carry (a 8K PNG is about 100 MB).
pub const MAX_STREAM_IMAGE_BYTES: usize = 256 << 20;

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

/// Frames decoded from a stream of JPEG/PNG images (`--frames -`: standard input).
pub struct ImageStreamSource<R: Read> {
    reader: BufReader<R>,
    path: PathBuf,
    size: (u32, u32),
    next: usize,
    /// The first frame, decoded by `open` for the size.
    first: Option<RgbImage>,
    limit: usize,
}

impl ImageStreamSource<std::io::Stdin> {
    /// Standard input, named `-` in messages.
    pub fn stdin() -> Result<Self, FrameError> {
        Self::new(std::io::stdin(), Path::new("-"))
    }
}

impl<R: Read> ImageStreamSource<R> {
    /// Reads and decodes the first image (for the frame size); `name` is what
    /// messages call the stream. An empty stream is an error.
    pub fn new(reader: R, name: &Path) -> Result<Self, FrameError> {
        Self::with_limit(reader, name, MAX_STREAM_IMAGE_BYTES)
    }

    /// [`ImageStreamSource::new`] with another largest image (bytes).
    pub fn with_limit(reader: R, name: &Path, limit: usize) -> Result<Self, FrameError> {
        let mut source = Self {
            reader: BufReader::with_capacity(1 << 16, reader),
            path: name.to_path_buf(),
            size: (0, 0),
            next: 0,
            first: None,
            limit,
        };
        let first = source.read_frame(0)?.ok_or_else(|| FrameError::Video {
            path: source.path.clone(),
            message: "the stream ended before its first image (expected JPEG or PNG images, \
                      e.g. from `ffmpeg -i INPUT -f image2pipe -c:v mjpeg -`)"
                .into(),
        })?;
        source.size = first.dimensions();
        source.first = Some(first);
        Ok(source)
    }

    fn frame_name(&self, index: usize) -> String {
        format!("{} image {}", self.path.display(), index + 1)
    }

    /// Image `index` of the stream, decoded; `None` at the end of the stream.
    fn read_frame(&mut self, index: usize) -> Result<Option<RgbImage>, FrameError> {
        let name = self.frame_name(index);
        let bytes = match next_image(&mut self.reader, self.limit) {
            Ok(Some(b)) => b,
            Ok(None) => return Ok(None),
            Err(StreamError::Io(e)) => return Err(FrameError::io(&self.path, e)),
            Err(StreamError::Malformed(m)) => {
                return Err(FrameError::Decode {
                    frame: name,
                    message: m,
                })
            }
        };
        decode_image(&bytes, &name).map(Some)
    }
}

impl<R: Read> FrameSource for ImageStreamSource<R> {
    fn next_frame(&mut self) -> Result<Option<Frame>, FrameError> {
        let index = self.next;
        let image = match self.first.take() {
            Some(first) => first,
            None => match self.read_frame(index)? {
                Some(i) => i,
                None => return Ok(None),
            },
        };
        self.next += 1;
        let name = self.frame_name(index);
        Frame::of_size(index, name, image, self.size).map(Some)
    }

    fn len(&self) -> Option<usize> {
        None
    }

    fn frame_size(&self) -> (u32, u32) {
        self.size
    }

    fn path(&self) -> &Path {
        &self.path
    }
}

enum StreamError {
    Io(std::io::Error),
    Malformed(String),
}

/// Collects one image's bytes, refusing to grow past the limit.
struct Collect<'a, R: Read> {
    reader: &'a mut BufReader<R>,
    bytes: Vec<u8>,
    limit: usize,
    kind: &'static str,
}

impl<R: Read> Collect<'_, R> {
    /// The next byte, kept; `Malformed` at the end of the stream.
    fn byte(&mut self) -> Result<u8, StreamError> {
        let mut b = [0u8];
        loop {
            match self.reader.read(&mut b) {
                Ok(0) => {
                    return Err(StreamError::Malformed(format!(
                        "the stream ends inside a {} after {} bytes (the image is cut off)",
                        self.kind,
                        self.bytes.len()
                    )))
                }
                Ok(_) => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(StreamError::Io(e)),
            }
        }
        self.keep(&b)?;
        Ok(b[0])
    }

    /// `n` more bytes, kept (read in pieces: `n` is what the stream declares).
    fn bytes(&mut self, mut n: usize) -> Result<(), StreamError> {
        let mut buf = [0u8; 8192];
        while n > 0 {
            let k = n.min(buf.len());
            match self.reader.read(&mut buf[..k]) {
                Ok(0) => {
                    return Err(StreamError::Malformed(format!(
                        "the stream ends inside a {} after {} bytes (the image is cut off)",
                        self.kind,
                        self.bytes.len()
                    )))
                }
                Ok(got) => {
                    self.keep(&buf[..got])?;
                    n -= got;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(StreamError::Io(e)),
            }
        }
        Ok(())
    }

    fn keep(&mut self, b: &[u8]) -> Result<(), StreamError> {
        if self.bytes.len() + b.len() > self.limit {
            let limit = if self.limit >= 1 << 20 {
                format!("{} MiB", self.limit >> 20)
            } else {
                format!("{} bytes", self.limit)
            };
            return Err(StreamError::Malformed(format!(
                "a {} larger than {limit} (no end found; a stream of JPEG or PNG images is expected)",
                self.kind
            )));
        }
        self.bytes.extend_from_slice(b);
        Ok(())
    }

    fn u16(&mut self) -> Result<usize, StreamError> {
        Ok(((self.byte()? as usize) << 8) | self.byte()? as usize)
    }
}

/// The next whole image of the stream, `None` at a clean end (nothing more, or
/// only white space: some tools end the stream with a newline).
fn next_image<R: Read>(
    reader: &mut BufReader<R>,
    limit: usize,
) -> Result<Option<Vec<u8>>, StreamError> {
    // the first byte that is not white space
    let mut first = [0u8];
    loop {
        match reader.read(&mut first) {
            Ok(0) => return Ok(None),
            Ok(_) if first[0].is_ascii_whitespace() => continue,
            Ok(_) => break,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(StreamError::Io(e)),
        }
    }
    let mut c = Collect {
        reader,
        bytes: vec![first[0]],
        limit,
        kind: "JPEG",
    };
    match first[0] {
        0xFF => jpeg(&mut c)?,
        0x89 => {
            c.kind = "PNG";
            png(&mut c)?
        }
        b => {
            return Err(StreamError::Malformed(format!(
                "byte 0x{b:02X} starts neither a JPEG (FF D8) nor a PNG (89 50 4E 47): the stream \
                 must be JPEG or PNG images one after another"
            )))
        }
    }
    Ok(Some(c.bytes))
}

/// A JPEG after its first byte: SOI, then marker segments up to EOI; a scan's
/// entropy-coded data runs to the next marker that is not a stuffed 0xFF00 or
/// a restart marker.
fn jpeg<R: Read>(c: &mut Collect<'_, R>) -> Result<(), StreamError> {
    if c.byte()? != 0xD8 {
        return Err(StreamError::Malformed(
            "0xFF not followed by a start-of-image marker (D8): not a JPEG".into(),
        ));
    }
    // the code of the marker to handle next, when a scan's data ended at it
    let mut pending: Option<u8> = None;
    loop {
        let code = match pending.take() {
            Some(code) => code,
            None => {
                // segments follow each other; fill bytes (more 0xFF) are allowed
                let mut b = c.byte()?;
                if b != 0xFF {
                    return Err(StreamError::Malformed(format!(
                        "byte 0x{b:02X} where a JPEG marker was expected (the image is damaged)"
                    )));
                }
                while b == 0xFF {
                    b = c.byte()?;
                }
                b
            }
        };
        match code {
            0xD9 => return Ok(()),
            0xD0..=0xD7 | 0x01 => {}
            0x00 => {
                return Err(StreamError::Malformed(
                    "a stuffed byte outside a scan (the image is damaged)".into(),
                ))
            }
            0xD8 => {
                return Err(StreamError::Malformed(
                    "a second start-of-image marker before the end of the image (a cut-off JPEG \
                     followed by the next one)"
                        .into(),
                ))
            }
            0xDA => {
                let len = c.u16()?;
                if len < 2 {
                    return Err(StreamError::Malformed(format!(
                        "a scan header of length {len} (at least 2)"
                    )));
                }
                c.bytes(len - 2)?;
                // entropy-coded data up to the next real marker
                loop {
                    if c.byte()? != 0xFF {
                        continue;
                    }
                    let mut b = c.byte()?;
                    while b == 0xFF {
                        b = c.byte()?;
                    }
                    match b {
                        0x00 | 0xD0..=0xD7 => continue,
                        code => {
                            pending = Some(code);
                            break;
                        }
                    }
                }
            }
            _ => {
                let len = c.u16()?;
                if len < 2 {
                    return Err(StreamError::Malformed(format!(
                        "a JPEG segment (marker 0x{code:02X}) of length {len} (at least 2)"
                    )));
                }
                c.bytes(len - 2)?;
            }
        }
    }
}

/// A PNG after its first byte: the signature, then chunks up to `IEND`.
fn png<R: Read>(c: &mut Collect<'_, R>) -> Result<(), StreamError> {
    for &want in &PNG_SIGNATURE[1..] {
        if c.byte()? != want {
            return Err(StreamError::Malformed(
                "0x89 not followed by the rest of the PNG signature: not a PNG".into(),
            ));
        }
    }
    loop {
        let mut len = 0usize;
        for _ in 0..4 {
            len = (len << 8) | c.byte()? as usize;
        }
        if len > 0x7FFF_FFFF {
            return Err(StreamError::Malformed(format!(
                "a PNG chunk of {len} bytes (at most 2^31 - 1)"
            )));
        }
        let mut kind = [0u8; 4];
        for k in &mut kind {
            *k = c.byte()?;
        }
        if !kind.iter().all(u8::is_ascii_alphabetic) {
            return Err(StreamError::Malformed(format!(
                "a PNG chunk type {kind:02X?} that is not four letters (the image is damaged)"
            )));
        }
        // the data, then the CRC
        c.bytes(len + 4)?;
        if &kind == b"IEND" {
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encoded(format: image::ImageFormat, w: u32, h: u32, tint: u8) -> Vec<u8> {
        let img = RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8 * 9, y as u8 * 7, tint]));
        let mut out = std::io::Cursor::new(Vec::new());
        image::DynamicImage::ImageRgb8(img)
            .write_to(&mut out, format)
            .unwrap();
        out.into_inner()
    }

    fn frames(bytes: Vec<u8>) -> Result<Vec<RgbImage>, FrameError> {
        let mut s = ImageStreamSource::new(std::io::Cursor::new(bytes), Path::new("-"))?;
        let mut out = Vec::new();
        while let Some(f) = s.next_frame()? {
            out.push(f.image);
        }
        Ok(out)
    }

    #[test]
    fn jpegs_and_pngs_one_after_another() {
        let jpg = encoded(image::ImageFormat::Jpeg, 24, 16, 10);
        let png = encoded(image::ImageFormat::Png, 24, 16, 200);
        let mut stream = Vec::new();
        for b in [&jpg, &png, &jpg] {
            stream.extend_from_slice(b);
        }
        stream.push(b'\n');
        let f = frames(stream).unwrap();
        assert_eq!(f.len(), 3);
        assert_eq!(f[1], decode_image(&png, "x").unwrap());
        assert_eq!(f[0], f[2]);
    }

    #[test]
    fn a_cut_stream_another_size_and_garbage_are_errors_naming_the_image() {
        let jpg = encoded(image::ImageFormat::Jpeg, 24, 16, 10);
        let mut cut = jpg.clone();
        cut.extend_from_slice(&jpg[..jpg.len() / 2]);
        let e = frames(cut).unwrap_err().to_string();
        assert!(e.contains("- image 2") && e.contains("cut off"), "{e}");
        let mut two = jpg.clone();
        two.extend_from_slice(&encoded(image::ImageFormat::Png, 8, 8, 0));
        let e = frames(two).unwrap_err().to_string();
        assert!(e.contains("image 2 is 8x8") && e.contains("24x16"), "{e}");
        let e = frames(b"hello".to_vec()).unwrap_err().to_string();
        assert!(e.contains("neither a JPEG"), "{e}");
        let e = frames(Vec::new()).unwrap_err().to_string();
        assert!(e.contains("before its first image"), "{e}");
        // a PNG chunk that declares 2 GB: refused as it grows past the limit,
        // never allocated
        let mut png = encoded(image::ImageFormat::Png, 8, 8, 0);
        png.truncate(8);
        png.extend_from_slice(&0x7000_0000u32.to_be_bytes());
        png.extend_from_slice(b"IDAT");
        png.extend_from_slice(&[0u8; 4096]);
        let s = ImageStreamSource::with_limit(std::io::Cursor::new(png), Path::new("-"), 1024);
        let e = s.err().unwrap().to_string();
        assert!(e.contains("larger than"), "{e}");
    }
}
