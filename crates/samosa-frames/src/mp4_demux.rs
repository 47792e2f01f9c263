//! A defensive MP4 (ISO BMFF) demuxer for the first H.264 video track.
//!
//! Nothing a file declares is trusted: every box lies inside its parent and
//! the file, every table's entry count fits the bytes of its box, the sample
//! tables agree with each other on the sample count before a sample is read,
//! and a sample's bytes are read only when they lie inside the file. So a
//! crafted or damaged file is an error naming what is wrong, never a panic,
//! an endless loop or an allocation of what it merely declares.
//!
//! Boxes read (ISO/IEC 14496-12 and -15): `moov/trak/{tkhd, mdia/{mdhd,
//! hdlr, minf/stbl/{stsd/avc1/avcC, stts, ctts, stsc, stsz, stco|co64}}}`.
//! Fragmented files (`mvex`, `moof`) and compact sample sizes (`stz2`) are
//! refused as unsupported.

use std::io::{Read, Seek, SeekFrom};

/// The most bytes of a `moov` box read into memory (its tables).
const MAX_MOOV_BYTES: u64 = 1 << 30;
/// The most bytes of one sample (an H.264 access unit).
const MAX_SAMPLE_BYTES: u64 = 256 << 20;

/// Why a file could not be demuxed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DemuxError {
    /// The file is damaged or is not an MP4 file.
    Malformed(String),
    /// A valid MP4 that this demuxer does not read (another codec, a
    /// fragmented file): the `ffmpeg` feature reads it.
    Unsupported(String),
    /// The file could not be read.
    Io(String),
}

impl std::fmt::Display for DemuxError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Malformed(m) | Self::Unsupported(m) | Self::Io(m) => f.write_str(m),
        }
    }
}

type Result<T> = std::result::Result<T, DemuxError>;

fn malformed<T>(message: impl Into<String>) -> Result<T> {
    Err(DemuxError::Malformed(message.into()))
}

fn io_error(e: std::io::Error) -> DemuxError {
    DemuxError::Io(e.to_string())
}

/// The H.264 decoder configuration of an `avcC` box.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AvcConfig {
    /// Bytes of the length field before each NAL unit of a sample (1, 2 or 4).
    pub length_size: usize,
    /// Sequence parameter sets, without start codes.
    pub sps: Vec<Vec<u8>>,
    /// Picture parameter sets, without start codes.
    pub pps: Vec<Vec<u8>>,
}

/// One coded frame of the track.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mp4Sample {
    /// 1-based sample number, in decode order.
    pub number: u32,
    /// The sample's bytes (length-prefixed NAL units).
    pub bytes: Vec<u8>,
    /// Decode time in the track's timescale.
    pub decode_time: u64,
    /// Composition (presentation) time minus decode time.
    pub composition_offset: i32,
}

#[derive(Debug, Clone, Copy)]
struct RunEntry {
    count: u32,
    value: u32,
}

#[derive(Debug, Clone, Copy)]
struct ChunkRun {
    first_chunk: u32,
    samples_per_chunk: u32,
}

#[derive(Debug, Clone)]
enum SampleSizes {
    Uniform(u32),
    Table(Vec<u32>),
}

/// Position in the sample tables of the next sample to read.
#[derive(Debug, Clone, Default)]
struct Cursor {
    /// 0-based index of the next sample.
    sample: u32,
    time_run: usize,
    time_left: u32,
    decode_time: u64,
    offset_run: usize,
    offset_left: u32,
    chunk_run: usize,
    /// 1-based chunk the next sample is in (0 before the first).
    chunk: u32,
    chunk_left: u32,
    byte_offset: u64,
}

/// The first video track of an MP4 file and a reader of its samples in
/// decode order.
pub struct Mp4Demuxer<R> {
    reader: R,
    file_len: u64,
    track_id: u32,
    timescale: u32,
    duration: u64,
    sample_count: u32,
    avc: AvcConfig,
    times: Vec<RunEntry>,
    offsets: Vec<RunEntry>,
    chunk_runs: Vec<ChunkRun>,
    chunk_offsets: Vec<u64>,
    sizes: SampleSizes,
    cursor: Cursor,
}

/// A box inside a byte buffer: its type, payload and offset in the file.
struct Bx<'a> {
    kind: [u8; 4],
    payload: &'a [u8],
    /// File offset of the box's first byte.
    start: u64,
    /// File offset of the payload.
    offset: u64,
}

fn fourcc(kind: [u8; 4]) -> String {
    kind.iter()
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            }
        })
        .collect()
}

/// The child boxes of `data` (which starts at file offset `base`).
fn children(data: &[u8], base: u64) -> Result<Vec<Bx<'_>>> {
    let mut out = Vec::new();
    let mut pos = 0usize;
    while pos < data.len() {
        let offset = base + pos as u64;
        let rest = &data[pos..];
        if rest.len() < 8 {
            return malformed(format!(
                "{} stray bytes at offset {offset}, too short for a box header",
                rest.len()
            ));
        }
        let size32 = u32::from_be_bytes(rest[0..4].try_into().unwrap());
        let kind: [u8; 4] = rest[4..8].try_into().unwrap();
        let (size, header) = match size32 {
            0 => {
                return malformed(format!(
                    "box '{}' at offset {offset} has size 0, which only a top-level box may have",
                    fourcc(kind)
                ))
            }
            1 => {
                if rest.len() < 16 {
                    return malformed(format!(
                        "box '{}' at offset {offset} is cut off in its 64-bit size",
                        fourcc(kind)
                    ));
                }
                (u64::from_be_bytes(rest[8..16].try_into().unwrap()), 16u64)
            }
            n => (n as u64, 8u64),
        };
        if size < header {
            return malformed(format!(
                "box '{}' at offset {offset} declares {size} bytes, less than its own header",
                fourcc(kind)
            ));
        }
        if size > rest.len() as u64 {
            return malformed(format!(
                "box '{}' at offset {offset} declares {size} bytes but its parent has only {} left",
                fourcc(kind),
                rest.len()
            ));
        }
        out.push(Bx {
            kind,
            payload: &rest[header as usize..size as usize],
            start: offset,
            offset: offset + header,
        });
        pos += size as usize;
    }
    Ok(out)
}

fn find<'a, 'b>(boxes: &'b [Bx<'a>], kind: &[u8; 4]) -> Option<&'b Bx<'a>> {
    boxes.iter().find(|b| &b.kind == kind)
}

fn require<'a, 'b>(boxes: &'b [Bx<'a>], kind: &[u8; 4], parent: &str) -> Result<&'b Bx<'a>> {
    find(boxes, kind).map_or_else(
        || {
            malformed(format!(
                "{parent} has no '{}' box",
                std::str::from_utf8(kind).unwrap_or("?")
            ))
        },
        Ok,
    )
}

/// Big-endian reads from a box payload, each checked against its end.
struct Fields<'a> {
    data: &'a [u8],
    pos: usize,
    what: String,
}

impl<'a> Fields<'a> {
    fn new(b: &Bx<'a>) -> Self {
        Self {
            data: b.payload,
            pos: 0,
            what: format!("'{}' box at offset {}", fourcc(b.kind), b.start),
        }
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.data.len() - self.pos < n {
            return malformed(format!(
                "the {} is cut off ({} bytes, needs at least {})",
                self.what,
                self.data.len(),
                self.pos + n
            ));
        }
        let out = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn u8(&mut self) -> Result<u8> {
        Ok(self.bytes(1)?[0])
    }
    fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_be_bytes(self.bytes(2)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_be_bytes(self.bytes(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_be_bytes(self.bytes(8)?.try_into().unwrap()))
    }

    /// The version byte of a full box (flags skipped).
    fn version(&mut self) -> Result<u8> {
        let v = self.u8()?;
        self.bytes(3)?;
        Ok(v)
    }

    /// An entry count followed by entries of `entry_bytes` each: the count,
    /// checked to fit what is left of the box.
    fn count(&mut self, entry_bytes: usize) -> Result<usize> {
        let count = self.u32()? as u64;
        let left = (self.data.len() - self.pos) as u64;
        if count * entry_bytes as u64 > left {
            return malformed(format!(
                "the {} declares {count} entries of {entry_bytes} bytes but holds only {left} bytes",
                self.what
            ));
        }
        Ok(count as usize)
    }
}

/// Reads the `moov` box's payload (and its file offset) from a file of
/// `file_len` bytes, walking the top-level boxes.
fn read_moov<R: Read + Seek>(reader: &mut R, file_len: u64) -> Result<(Vec<u8>, u64)> {
    let mut pos = 0u64;
    let mut moov = None;
    let mut boxes = 0usize;
    while pos < file_len {
        reader.seek(SeekFrom::Start(pos)).map_err(io_error)?;
        let mut header = [0u8; 16];
        let avail = (file_len - pos).min(16) as usize;
        if avail < 8 {
            return malformed(format!(
                "{avail} stray bytes at offset {pos} at the end of the file, too short for a box"
            ));
        }
        reader.read_exact(&mut header[..avail]).map_err(io_error)?;
        let size32 = u32::from_be_bytes(header[0..4].try_into().unwrap());
        let kind: [u8; 4] = header[4..8].try_into().unwrap();
        if boxes == 0 && !kind.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
            return malformed("not an MP4 file (it does not start with a box)");
        }
        boxes += 1;
        let (size, header_len) = match size32 {
            0 => (file_len - pos, 8),
            1 => {
                if avail < 16 {
                    return malformed(format!(
                        "box '{}' at offset {pos} is cut off in its 64-bit size",
                        fourcc(kind)
                    ));
                }
                (u64::from_be_bytes(header[8..16].try_into().unwrap()), 16)
            }
            n => (n as u64, 8),
        };
        if size < header_len {
            return malformed(format!(
                "box '{}' at offset {pos} declares {size} bytes, less than its own header",
                fourcc(kind)
            ));
        }
        let end = pos.saturating_add(size);
        match &kind {
            b"moov" => {
                if moov.is_some() {
                    return malformed(format!("a second 'moov' box at offset {pos}"));
                }
                if end > file_len {
                    return malformed(format!(
                        "the 'moov' box at offset {pos} declares {size} bytes, but the file ends \
                         {} bytes after it starts (the file is truncated)",
                        file_len - pos
                    ));
                }
                let len = size - header_len;
                if len > MAX_MOOV_BYTES {
                    return malformed(format!(
                        "the 'moov' box declares {len} bytes, more than the {MAX_MOOV_BYTES} read"
                    ));
                }
                let mut data = vec![0u8; len as usize];
                reader
                    .seek(SeekFrom::Start(pos + header_len))
                    .map_err(io_error)?;
                reader.read_exact(&mut data).map_err(io_error)?;
                moov = Some((data, pos + header_len));
            }
            b"moof" => {
                return Err(DemuxError::Unsupported(
                    "a fragmented MP4 ('moof' boxes)".into(),
                ))
            }
            // A truncated media box loses samples, which are reported when read.
            b"mdat" => {}
            _ if end > file_len => {
                return malformed(format!(
                    "box '{}' at offset {pos} declares {size} bytes, past the end of the file \
                     ({file_len} bytes; the file is truncated)",
                    fourcc(kind)
                ))
            }
            _ => {}
        }
        pos = end;
    }
    moov.map_or_else(
        || {
            malformed(
                "no 'moov' box (the index of an MP4): not an MP4 file, or a recording that was \
                 never finished",
            )
        },
        Ok,
    )
}

/// (track id, handler type, the `trak` box) of each track.
fn tracks<'a>(moov: &[Bx<'a>]) -> Result<Vec<(u32, [u8; 4], Bx<'a>)>> {
    let mut out = Vec::new();
    for trak in moov.iter().filter(|b| &b.kind == b"trak") {
        let inner = children(trak.payload, trak.offset)?;
        let what = format!("the 'trak' box at offset {}", trak.start);
        let mut tkhd = Fields::new(require(&inner, b"tkhd", &what)?);
        let track_id = if tkhd.version()? == 1 {
            tkhd.bytes(16)?;
            tkhd.u32()?
        } else {
            tkhd.bytes(8)?;
            tkhd.u32()?
        };
        let mdia = require(&inner, b"mdia", &what)?;
        let mdia_children = children(mdia.payload, mdia.offset)?;
        let mut hdlr = Fields::new(require(
            &mdia_children,
            b"hdlr",
            &format!("track {track_id}"),
        )?);
        hdlr.version()?;
        hdlr.bytes(4)?;
        let handler: [u8; 4] = hdlr.bytes(4)?.try_into().unwrap();
        out.push((
            track_id,
            handler,
            Bx {
                kind: trak.kind,
                payload: trak.payload,
                start: trak.start,
                offset: trak.offset,
            },
        ));
    }
    Ok(out)
}

fn parse_avcc(b: &Bx<'_>) -> Result<AvcConfig> {
    let mut f = Fields::new(b);
    let version = f.u8()?;
    if version != 1 {
        return malformed(format!(
            "the avcC box at offset {} has configuration version {version}, not 1",
            b.start
        ));
    }
    f.bytes(3)?;
    let length_size = (f.u8()? & 3) as usize + 1;
    if length_size == 3 {
        return malformed(format!(
            "the avcC box at offset {} declares NAL lengths of 3 bytes (H.264 allows 1, 2 or 4)",
            b.start
        ));
    }
    let n_sps = (f.u8()? & 0x1f) as usize;
    let sps = parameter_sets(&mut f, n_sps)?;
    let n_pps = f.u8()? as usize;
    let pps = parameter_sets(&mut f, n_pps)?;
    Ok(AvcConfig {
        length_size,
        sps,
        pps,
    })
}

fn parameter_sets(f: &mut Fields<'_>, count: usize) -> Result<Vec<Vec<u8>>> {
    (0..count)
        .map(|_| {
            let len = f.u16()? as usize;
            Ok(f.bytes(len)?.to_vec())
        })
        .collect()
}

/// `(count, value)` runs of a time-to-sample or composition-offset table,
/// and the samples they cover.
fn runs(b: &Bx<'_>) -> Result<(Vec<RunEntry>, u64)> {
    let mut f = Fields::new(b);
    f.version()?;
    let n = f.count(8)?;
    let mut entries = Vec::with_capacity(n);
    let mut total = 0u64;
    for _ in 0..n {
        let count = f.u32()?;
        let value = f.u32()?;
        total += count as u64;
        entries.push(RunEntry { count, value });
    }
    Ok((entries, total))
}

impl<R: Read + Seek> Mp4Demuxer<R> {
    /// Reads and checks the index of the first video track (lowest track
    /// id) of an MP4 of `file_len` bytes.
    pub fn new(mut reader: R, file_len: u64) -> Result<Self> {
        let (moov_data, moov_offset) = read_moov(&mut reader, file_len)?;
        let moov = children(&moov_data, moov_offset)?;
        if find(&moov, b"mvex").is_some() {
            return Err(DemuxError::Unsupported(
                "a fragmented MP4 (an 'mvex' box)".into(),
            ));
        }
        let (track_id, _, trak) = tracks(&moov)?
            .into_iter()
            .filter(|(_, handler, _)| handler == b"vide")
            .min_by_key(|(id, _, _)| *id)
            .ok_or_else(|| DemuxError::Malformed("the file has no video track".into()))?;
        let name = format!("video track {track_id}");
        let inner = children(trak.payload, trak.offset)?;
        let mdia = require(&inner, b"mdia", &name)?;
        let mdia = children(mdia.payload, mdia.offset)?;
        let mut mdhd = Fields::new(require(&mdia, b"mdhd", &name)?);
        let (timescale, duration) = if mdhd.version()? == 1 {
            mdhd.bytes(16)?;
            (mdhd.u32()?, mdhd.u64()?)
        } else {
            mdhd.bytes(8)?;
            (mdhd.u32()?, mdhd.u32()? as u64)
        };
        let minf = require(&mdia, b"minf", &name)?;
        let minf = children(minf.payload, minf.offset)?;
        // The data references are not needed to read samples, but a damaged
        // one is a damaged file.
        if let Some(dinf) = find(&minf, b"dinf") {
            let dinf = children(dinf.payload, dinf.offset)?;
            if let Some(dref) = find(&dinf, b"dref") {
                let mut f = Fields::new(dref);
                f.version()?;
                f.u32()?;
                children(&dref.payload[8..], dref.offset + 8)?;
            }
        }
        let stbl = require(&minf, b"stbl", &name)?;
        let stbl = children(stbl.payload, stbl.offset)?;

        let avc = sample_entry(require(&stbl, b"stsd", &name)?)?;

        if find(&stbl, b"stz2").is_some() && find(&stbl, b"stsz").is_none() {
            return Err(DemuxError::Unsupported(
                "compact sample sizes (an 'stz2' box)".into(),
            ));
        }
        let stsz_box = require(&stbl, b"stsz", &name)?;
        let mut stsz = Fields::new(stsz_box);
        stsz.version()?;
        let uniform = stsz.u32()?;
        let (sizes, sample_count) = if uniform == 0 {
            let n = stsz.count(4)?;
            let table = (0..n).map(|_| stsz.u32()).collect::<Result<Vec<_>>>()?;
            (SampleSizes::Table(table), n as u64)
        } else {
            let n = stsz.u32()? as u64;
            // Declared without a table: n samples of `uniform` bytes must fit the file.
            if n * uniform as u64 > file_len {
                return malformed(format!(
                    "the 'stsz' box declares {n} samples of {uniform} bytes, more than the file's \
                     {file_len} bytes"
                ));
            }
            (SampleSizes::Uniform(uniform), n)
        };
        if sample_count == 0 {
            return malformed("the video track has no frames");
        }
        let sample_count = sample_count as u32;

        let (times, timed) = runs(require(&stbl, b"stts", &name)?)?;
        if timed != sample_count as u64 {
            return malformed(format!(
                "the 'stts' box (sample times) covers {timed} samples, but the track has \
                 {sample_count}"
            ));
        }
        let offsets = match find(&stbl, b"ctts") {
            None => Vec::new(),
            Some(ctts) => {
                let (entries, covered) = runs(ctts)?;
                if covered != sample_count as u64 {
                    return malformed(format!(
                        "the 'ctts' box (composition offsets) covers {covered} samples, but the \
                         track has {sample_count}"
                    ));
                }
                entries
            }
        };

        let chunk_offsets = match (find(&stbl, b"stco"), find(&stbl, b"co64")) {
            (Some(b), _) => {
                let mut f = Fields::new(b);
                f.version()?;
                let n = f.count(4)?;
                (0..n)
                    .map(|_| f.u32().map(u64::from))
                    .collect::<Result<Vec<_>>>()?
            }
            (None, Some(b)) => {
                let mut f = Fields::new(b);
                f.version()?;
                let n = f.count(8)?;
                (0..n).map(|_| f.u64()).collect::<Result<Vec<_>>>()?
            }
            (None, None) => return malformed(format!("{name} has no 'stco' or 'co64' box")),
        };
        let chunk_runs = chunk_runs(require(&stbl, b"stsc", &name)?, chunk_offsets.len())?;
        let chunked = chunk_runs
            .iter()
            .enumerate()
            .map(|(i, run)| {
                let next = chunk_runs
                    .get(i + 1)
                    .map_or(chunk_offsets.len() as u64 + 1, |n| n.first_chunk as u64);
                (next - run.first_chunk as u64) * run.samples_per_chunk as u64
            })
            .sum::<u64>();
        if chunked != sample_count as u64 {
            return malformed(format!(
                "the 'stsc' box puts {chunked} samples in the {} chunks, but the track has \
                 {sample_count}",
                chunk_offsets.len()
            ));
        }
        Ok(Self {
            reader,
            file_len,
            track_id,
            timescale,
            duration,
            sample_count,
            avc,
            times,
            offsets,
            chunk_runs,
            chunk_offsets,
            sizes,
            cursor: Cursor::default(),
        })
    }

    /// The track's id in the file.
    pub fn track_id(&self) -> u32 {
        self.track_id
    }

    /// Samples (frames) in the track.
    pub fn sample_count(&self) -> u32 {
        self.sample_count
    }

    /// The track's duration in seconds, when its timescale is positive.
    pub fn duration_seconds(&self) -> Option<f64> {
        (self.timescale > 0).then(|| self.duration as f64 / self.timescale as f64)
    }

    /// The H.264 configuration (parameter sets, NAL length size).
    pub fn avc(&self) -> &AvcConfig {
        &self.avc
    }

    /// Whether composition offsets differ between samples: frames are
    /// stored out of presentation order (B-frames).
    pub fn has_reordered_frames(&self) -> bool {
        self.offsets.windows(2).any(|w| w[0].value != w[1].value)
    }

    /// The next sample in decode order, `None` after the last. An error
    /// names the sample; after one, the demuxer should not be read further.
    pub fn next_sample(&mut self) -> Result<Option<Mp4Sample>> {
        let c = &mut self.cursor;
        if c.sample >= self.sample_count {
            return Ok(None);
        }
        let number = c.sample + 1;
        let damaged = |what: &str| {
            DemuxError::Malformed(format!("sample {number}: {what} (the index is damaged)"))
        };
        // Table totals were checked on open, so no run ends early.
        while c.time_left == 0 {
            let run = self
                .times
                .get(c.time_run)
                .ok_or_else(|| damaged("no time"))?;
            c.time_left = run.count;
            c.time_run += 1;
        }
        c.time_left -= 1;
        let decode_time = c.decode_time;
        let delta = self.times[c.time_run - 1].value;
        c.decode_time = c.decode_time.saturating_add(delta as u64);
        let composition_offset = if self.offsets.is_empty() {
            0
        } else {
            while c.offset_left == 0 {
                let run = self
                    .offsets
                    .get(c.offset_run)
                    .ok_or_else(|| damaged("no composition offset"))?;
                c.offset_left = run.count;
                c.offset_run += 1;
            }
            c.offset_left -= 1;
            self.offsets[c.offset_run - 1].value as i32
        };
        if c.chunk_left == 0 {
            c.chunk += 1;
            while self
                .chunk_runs
                .get(c.chunk_run + 1)
                .is_some_and(|next| next.first_chunk <= c.chunk)
            {
                c.chunk_run += 1;
            }
            c.chunk_left = self.chunk_runs[c.chunk_run].samples_per_chunk;
            c.byte_offset = *self
                .chunk_offsets
                .get(c.chunk as usize - 1)
                .ok_or_else(|| damaged("its chunk is not in the file"))?;
        }
        c.chunk_left -= 1;
        let size = match &self.sizes {
            SampleSizes::Uniform(s) => *s,
            SampleSizes::Table(t) => t[c.sample as usize],
        } as u64;
        let start = c.byte_offset;
        let end = start.saturating_add(size);
        c.byte_offset = end;
        c.sample += 1;
        if size > MAX_SAMPLE_BYTES {
            return Err(damaged(&format!(
                "it declares {size} bytes, more than the {MAX_SAMPLE_BYTES} a frame may have"
            )));
        }
        if end > self.file_len {
            return malformed(format!(
                "sample {number} lies at bytes {start}..{end}, past the end of the file ({} \
                 bytes): the file is truncated or its index is damaged",
                self.file_len
            ));
        }
        self.reader.seek(SeekFrom::Start(start)).map_err(io_error)?;
        let mut bytes = vec![0u8; size as usize];
        self.reader.read_exact(&mut bytes).map_err(io_error)?;
        Ok(Some(Mp4Sample {
            number,
            bytes,
            decode_time,
            composition_offset,
        }))
    }
}

/// The sample-to-chunk runs, checked: the first starts at chunk 1, each
/// starts after the one before and within the `chunks` of the file, and
/// each chunk holds at least one sample.
fn chunk_runs(b: &Bx<'_>, chunks: usize) -> Result<Vec<ChunkRun>> {
    let mut f = Fields::new(b);
    f.version()?;
    let n = f.count(12)?;
    let mut out: Vec<ChunkRun> = Vec::with_capacity(n);
    for i in 0..n {
        let first_chunk = f.u32()?;
        let samples_per_chunk = f.u32()?;
        f.u32()?;
        let expected_first = if i == 0 { Some(1) } else { None };
        let bad = |why: &str| {
            malformed(format!(
                "the 'stsc' box's entry {} (first chunk {first_chunk}, {samples_per_chunk} \
                 samples each) {why}",
                i + 1
            ))
        };
        if expected_first.is_some_and(|e| e != first_chunk) {
            return bad("does not start at chunk 1");
        }
        if out.last().is_some_and(|p| p.first_chunk >= first_chunk) {
            return bad("does not come after the entry before it");
        }
        if first_chunk as u64 > chunks as u64 {
            return bad(&format!("names a chunk past the {chunks} in the file"));
        }
        if samples_per_chunk == 0 {
            return bad("puts no samples in its chunks");
        }
        out.push(ChunkRun {
            first_chunk,
            samples_per_chunk,
        });
    }
    if out.is_empty() {
        return malformed("the 'stsc' box (sample-to-chunk table) is empty");
    }
    Ok(out)
}

/// The `avcC` configuration of the first sample entry of an `stsd` box;
/// another codec is unsupported (named by its four-character code).
fn sample_entry(stsd: &Bx<'_>) -> Result<AvcConfig> {
    let mut f = Fields::new(stsd);
    f.version()?;
    let n = f.u32()?;
    let entries = children(&stsd.payload[f.pos..], stsd.offset + f.pos as u64)?;
    let entry = match entries.first() {
        Some(e) if n > 0 => e,
        _ => return malformed("the video track's 'stsd' box has no sample entry"),
    };
    if &entry.kind != b"avc1" {
        return Err(DemuxError::Unsupported(format!(
            "its video track (codec {}; the built-in decoder reads H.264 in avc1)",
            fourcc(entry.kind)
        )));
    }
    // A visual sample entry: 78 bytes of fixed fields, then boxes.
    const VISUAL_SAMPLE_ENTRY: usize = 78;
    if entry.payload.len() < VISUAL_SAMPLE_ENTRY {
        return malformed(format!(
            "the 'avc1' box at offset {} is cut off ({} bytes, needs {VISUAL_SAMPLE_ENTRY})",
            entry.start,
            entry.payload.len()
        ));
    }
    let boxes = children(
        &entry.payload[VISUAL_SAMPLE_ENTRY..],
        entry.offset + VISUAL_SAMPLE_ENTRY as u64,
    )?;
    parse_avcc(require(&boxes, b"avcC", "the H.264 track's 'avc1' box")?)
}
