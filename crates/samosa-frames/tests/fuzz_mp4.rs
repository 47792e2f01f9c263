//! The `.mp4` container path against crafted and mutated files: every box
//! size, table count and timescale may lie, the file may be cut anywhere.
//! Each input is an error naming what is wrong or frames, never a panic and
//! never a hang (each input runs under a time budget).
//!
//! Seeds (`tests/corpus/mp4/seed_*.mp4`, 64×48, 8 frames, made by
//! `ffmpeg -f lavfi -i testsrc=size=64x48:rate=10 -frames:v 8 -c:v libx264
//! -fflags +bitexact` with `-profile:v high -bf 2` (index last) and with
//! `-profile:v baseline -movflags +faststart` (index first)) and the crafted
//! files derived from them below.
#![cfg(feature = "h264")]

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::time::Duration;

use samosa_frames::{open_source, DemuxError, FrameError, Mp4Demuxer};
use samosa_fuzz::{mutate_bytes, sync_corpus, Fuzzer, Rng};

/// Boxes whose payload is a list of boxes (and how many bytes come before
/// that list).
fn container_prefix(kind: &[u8]) -> Option<usize> {
    match kind {
        b"moov" | b"trak" | b"mdia" | b"minf" | b"stbl" | b"dinf" | b"edts" | b"udta" | b"mvex" => {
            Some(0)
        }
        b"stsd" | b"dref" => Some(8),
        b"avc1" => Some(78),
        _ => None,
    }
}

/// A box found in a file: where its size field is, its type, its extent.
#[derive(Debug, Clone)]
struct Found {
    at: usize,
    kind: [u8; 4],
    size: usize,
}

/// Every box of `data` (a best-effort walk of the seed files, which are valid).
fn walk(data: &[u8], start: usize, end: usize, out: &mut Vec<Found>) {
    let mut pos = start;
    while pos + 8 <= end {
        let size = u32::from_be_bytes(data[pos..pos + 4].try_into().unwrap()) as usize;
        let kind: [u8; 4] = data[pos + 4..pos + 8].try_into().unwrap();
        let size = if size == 0 { end - pos } else { size };
        if size < 8 || pos + size > end {
            return;
        }
        out.push(Found {
            at: pos,
            kind,
            size,
        });
        if let Some(prefix) = container_prefix(&kind) {
            walk(data, pos + 8 + prefix, pos + size, out);
        }
        pos += size;
    }
}

fn boxes(data: &[u8]) -> Vec<Found> {
    let mut out = Vec::new();
    walk(data, 0, data.len(), &mut out);
    out
}

fn find(data: &[u8], kind: &[u8; 4]) -> Found {
    boxes(data)
        .into_iter()
        .find(|b| &b.kind == kind)
        .unwrap_or_else(|| panic!("no {} box", String::from_utf8_lossy(kind)))
}

fn put_u32(data: &mut [u8], at: usize, v: u32) {
    data[at..at + 4].copy_from_slice(&v.to_be_bytes());
}

fn seed(name: &str) -> Vec<u8> {
    std::fs::read(samosa_fuzz::corpus_dir("mp4").join(name)).unwrap()
}

fn crossing(name: &str) -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/videos"
    ))
    .join(name)
}

/// The cases the reliability round found, on one file: a sample-time
/// count of 0, boxes of size 0 inside the index, a shrunken track header,
/// tables that declare more entries than they hold, a cut file.
fn hostile_variants(file: &[u8]) -> Vec<(&'static str, Vec<u8>)> {
    let mut out = Vec::new();
    let stts = find(file, b"stts");
    let mut v = file.to_vec();
    put_u32(&mut v, stts.at + 16, 0);
    out.push(("stts_count_0", v));
    for (name, kind) in [
        ("dref_size_0", b"dref"),
        ("mdhd_size_0", b"mdhd"),
        ("stsd_size_0", b"stsd"),
    ] {
        let b = find(file, kind);
        let mut v = file.to_vec();
        put_u32(&mut v, b.at, 0);
        out.push((name, v));
    }
    let tkhd = find(file, b"tkhd");
    let mut v = file.to_vec();
    put_u32(&mut v, tkhd.at, 12);
    out.push(("tkhd_shrunk", v));
    for (name, kind) in [
        ("stsz_count_huge", b"stsz"),
        ("stco_count_huge", b"stco"),
        ("stsc_count_huge", b"stsc"),
    ] {
        let b = find(file, kind);
        let mut v = file.to_vec();
        // stsz: version/flags, sample size, count; the others: version/flags, count
        let count_at = b.at + if kind == b"stsz" { 16 } else { 12 };
        put_u32(&mut v, count_at, u32::MAX);
        out.push((name, v));
    }
    let stsz = find(file, b"stsz");
    let mut v = file.to_vec();
    put_u32(&mut v, stsz.at + 12, 1);
    put_u32(&mut v, stsz.at + 16, u32::MAX);
    out.push(("stsz_uniform_4g_samples", v));
    let mdhd = find(file, b"mdhd");
    let mut v = file.to_vec();
    put_u32(&mut v, mdhd.at + 20, 0);
    out.push(("mdhd_timescale_0", v));
    let mut v = file.to_vec();
    let sample = stsz.at + 20 + 4 * (samples(file) / 2);
    put_u32(&mut v, sample, 64 << 20);
    out.push(("sample_past_end", v));
    let (moov, mdat) = (find(file, b"moov"), find(file, b"mdat"));
    out.push(("cut_in_moov", file[..moov.at + 100].to_vec()));
    if moov.at < mdat.at {
        out.push(("cut_in_mdat", file[..mdat.at + mdat.size / 2].to_vec()));
    }
    out
}

/// The sample count of a valid file's `stsz` box.
fn samples(file: &[u8]) -> usize {
    let stsz = find(file, b"stsz");
    u32::from_be_bytes(file[stsz.at + 16..stsz.at + 20].try_into().unwrap()) as usize
}

fn crafted() -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for (tag, seed_name) in [
        ("high", "seed_high_bframes.mp4"),
        ("faststart", "seed_baseline_faststart.mp4"),
    ] {
        for (case, bytes) in hostile_variants(&seed(seed_name)) {
            out.push((format!("{tag}_{case}.mp4"), bytes));
        }
    }
    out
}

fn corpus() -> Vec<(String, Vec<u8>)> {
    let crafted = crafted();
    let named: Vec<(&str, Vec<u8>)> = crafted
        .iter()
        .map(|(n, b)| (n.as_str(), b.clone()))
        .collect();
    sync_corpus("mp4", &named)
}

/// What the demuxer makes of `input`: the number of samples read, or the error.
fn demux(input: &[u8]) -> Result<usize, DemuxError> {
    let mut d = Mp4Demuxer::new(Cursor::new(input), input.len() as u64)?;
    let mut n = 0;
    while let Some(s) = d.next_sample()? {
        n += 1;
        assert_eq!(s.number as usize, n);
        assert!(s.bytes.len() as u64 <= input.len() as u64);
    }
    assert_eq!(n, d.sample_count() as usize);
    Ok(n)
}

/// A mutation that knows the boxes: a size, a count, a timescale or a type
/// changed, the file cut, or plain byte edits.
fn mutate_mp4(rng: &mut Rng, input: &[u8], corpus: &[Vec<u8>]) -> Vec<u8> {
    let mut data = input.to_vec();
    for _ in 0..1 + rng.below(3) {
        let found = boxes(&data);
        if found.is_empty() || rng.chance(0.15) {
            data = mutate_bytes(rng, &data, corpus);
            continue;
        }
        let b = rng.pick(&found).clone();
        let interesting = [
            0u32,
            1,
            2,
            7,
            8,
            9,
            16,
            (b.size as u32).wrapping_sub(1),
            b.size as u32 + 1,
            0x7FFF_FFFF,
            0x8000_0000,
            u32::MAX,
        ];
        match rng.below(6) {
            0 => put_u32(&mut data, b.at, *rng.pick(&interesting)),
            1 | 2 => {
                // a field of the payload: counts, sizes, times, offsets
                let words = (b.size - 8) / 4;
                if words > 0 {
                    let at = b.at + 8 + 4 * rng.below(words.min(16));
                    let v = if rng.chance(0.5) {
                        *rng.pick(&interesting)
                    } else {
                        rng.next_u64() as u32
                    };
                    put_u32(&mut data, at, v);
                }
            }
            3 => {
                let kinds: [&[u8; 4]; 10] = [
                    b"moov", b"trak", b"mvex", b"moof", b"stco", b"co64", b"stz2", b"hvc1",
                    b"free", b"mdat",
                ];
                data[b.at + 4..b.at + 8].copy_from_slice(*rng.pick(&kinds));
            }
            4 => {
                let cut = rng.below(data.len() + 1);
                data.truncate(cut);
            }
            _ => {
                // bytes inside the box
                for _ in 0..1 + rng.below(4) {
                    let at = b.at + rng.below(b.size);
                    data[at] = rng.next_u64() as u8;
                }
            }
        }
    }
    data
}

#[test]
fn crafted_files_are_errors_that_say_what_is_wrong() {
    let corpus = corpus();
    assert_eq!(corpus.len(), 2 + crafted().len());
    for (name, bytes) in &corpus {
        let outcome = demux(bytes);
        let case = name
            .trim_end_matches(".mp4")
            .split_once('_')
            .map_or("", |(_, c)| c);
        if name.starts_with("seed_") || case == "mdhd_timescale_0" {
            // the timescale is not needed to read samples
            assert_eq!(outcome, Ok(8), "{name}");
            continue;
        }
        let err = outcome.expect_err(name).to_string();
        let expected = match case {
            "stts_count_0" => "'stts' box (sample times) covers",
            "dref_size_0" | "mdhd_size_0" | "stsd_size_0" => "has size 0",
            // the rest of the track header reads as a box
            "tkhd_shrunk" => "at offset",
            "stsz_count_huge" | "stco_count_huge" | "stsc_count_huge" => {
                "declares 4294967295 entries"
            }
            "stsz_uniform_4g_samples" => "declares 4294967295 samples of 1 bytes",
            "sample_past_end" => "past the end of the file",
            "cut_in_moov" | "cut_in_mdat" => "the file is truncated",
            other => panic!("unexpected corpus file {other}"),
        };
        println!("{name}: {err}");
        assert!(err.contains(expected), "{name}: {err}");
    }
}

#[test]
fn fuzz_mp4_container() {
    let seeds: Vec<Vec<u8>> = corpus().into_iter().map(|(_, b)| b).collect();
    let report = Fuzzer::new("mp4_container", 100_000)
        .with_time_budget(Duration::from_secs(5))
        .run_with(
            &seeds,
            |rng, input| mutate_mp4(rng, input, &seeds),
            |input, _| match demux(input) {
                Ok(_) => true,
                Err(e) => {
                    assert!(!e.to_string().is_empty());
                    false
                }
            },
        );
    assert_eq!(report.crashes, 0);
    assert!(
        report.accepted > 100 && report.accepted < report.inputs / 2,
        "{report:?}: the mutations should mostly break the file, sometimes not"
    );
}

fn drain(path: &Path) -> Result<usize, FrameError> {
    let mut source = open_source(path)?;
    let mut n = 0;
    while source.next_frame()?.is_some() {
        n += 1;
    }
    Ok(n)
}

/// Index mutations of the real Crossing videos (120 samples, several
/// chunks), demuxed.
#[test]
fn fuzz_crossing_index() {
    let seeds: Vec<Vec<u8>> = ["Crossing_h264_baseline.mp4", "Crossing_h264_high.mp4"]
        .into_iter()
        .map(|n| std::fs::read(crossing(n)).unwrap())
        .collect();
    let report = Fuzzer::new("mp4_crossing_index", 3_000)
        .with_time_budget(Duration::from_secs(5))
        .run_with(
            &seeds,
            |rng, input| mutate_mp4(rng, input, &seeds),
            |input, _| demux(input).is_ok(),
        );
    assert_eq!(report.crashes, 0);
}

/// Mutants decoded as a user's run would: demuxed and through OpenH264.
#[test]
fn fuzz_mp4_decoding() {
    let seeds: Vec<Vec<u8>> = corpus().into_iter().map(|(_, b)| b).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mutant.mp4");
    let report = Fuzzer::new("mp4_decoding", 20_000)
        .with_time_budget(Duration::from_secs(10))
        .run_with(
            &seeds,
            |rng, input| mutate_mp4(rng, input, &seeds),
            |input, _| {
                std::fs::write(&path, input).unwrap();
                match drain(&path) {
                    Ok(_) => true,
                    Err(e) => {
                        assert!(e.to_string().contains("mutant.mp4"), "{e}");
                        false
                    }
                }
            },
        );
    assert_eq!(report.crashes, 0);
}

/// The shared Crossing videos with the reliability round's edits: each an
/// error naming the file; the cut one delivers its whole frames first.
#[test]
fn damaged_crossing_videos_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["Crossing_h264_baseline.mp4", "Crossing_h264_high.mp4"] {
        let file = std::fs::read(crossing(name)).unwrap();
        for (case, bytes) in hostile_variants(&file) {
            let path = dir.path().join(format!("{case}-{name}"));
            std::fs::write(&path, &bytes).unwrap();
            match (case, drain(&path)) {
                ("mdhd_timescale_0", Ok(120)) => {}
                ("sample_past_end", Err(e)) => {
                    let msg = e.to_string();
                    assert!(
                        msg.contains(&format!("{case}-{name}")) && msg.contains("past the end"),
                        "{msg}"
                    );
                    // the frames before the cut are delivered
                    let mut source = open_source(&path).unwrap();
                    let mut frames = 0;
                    while let Ok(Some(_)) = source.next_frame() {
                        frames += 1;
                    }
                    assert!(frames > 40, "{case} {name}: {frames} frames before the cut");
                }
                (_, Err(e)) => {
                    assert!(e.to_string().contains(&format!("{case}-{name}")), "{e}")
                }
                (_, Ok(n)) => panic!("{case} {name}: {n} frames from a damaged file"),
            }
        }
    }
}
