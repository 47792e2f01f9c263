//! The TrackingNet test-server submission: a zip of `<seq>.txt` files at the
//! archive root, one comma-separated `x,y,w,h` per frame (what the devkit's
//! `evaluate` reads with `pandas.read_csv(sep=",")`).

use std::io::Write;
use std::path::Path;

use samosa_datasets::Sequence;

use crate::results::{format_result, read_result, ResultError, ResultFormat};

/// Why the submission archive could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SubmissionError {
    /// A sequence's result file is missing or unreadable.
    #[error(transparent)]
    Result(#[from] ResultError),
    /// A result file's box count differs from the sequence's frame count.
    #[error("{name}: {found} boxes for {expected} frames")]
    Length {
        /// The sequence's name.
        name: String,
        /// Frames of the sequence ([`Sequence::num_frames`]).
        expected: usize,
        /// Boxes in its result file.
        found: usize,
    },
    /// Creating or writing the zip archive failed.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The zip file, as displayed.
        path: String,
        /// The I/O or zip error.
        message: String,
    },
}

/// Packs the results in `results` of every sequence into `zip_path`.
pub fn write_trackingnet_submission(
    seqs: &[Sequence],
    results: &Path,
    zip_path: &Path,
) -> Result<usize, SubmissionError> {
    let werr = |e: &dyn std::fmt::Display| SubmissionError::Write {
        path: zip_path.display().to_string(),
        message: e.to_string(),
    };
    // written beside and renamed when complete: a short result leaves an
    // existing zip as it was
    let file = samosa_io::PartialFile::create(zip_path).map_err(|e| werr(&e))?;
    let mut zip = zip::ZipWriter::new(file);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for s in seqs {
        let boxes = read_result(results, &s.name)?;
        if boxes.len() != s.num_frames() {
            return Err(SubmissionError::Length {
                name: s.name.clone(),
                expected: s.num_frames(),
                found: boxes.len(),
            });
        }
        zip.start_file(format!("{}.txt", s.name), opts)
            .map_err(|e| werr(&e))?;
        zip.write_all(format_result(&boxes, ResultFormat::Txt).as_bytes())
            .map_err(|e| werr(&e))?;
    }
    zip.finish()
        .map_err(|e| werr(&e))?
        .commit()
        .map_err(|e| werr(&e))?;
    Ok(seqs.len())
}
