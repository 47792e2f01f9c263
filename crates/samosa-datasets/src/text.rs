//! Line-oriented parsing of annotation text files, with file and line in every error.

use std::path::Path;

use samosa_geometry::BBox;

use crate::DatasetError;

/// The most bytes of an annotation or result text file (LaSOT's longest
/// ground truth is about 0.3 MB).
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

pub(crate) fn read_text(path: &Path) -> Result<String, DatasetError> {
    samosa_io::read_text(path, MAX_TEXT_BYTES).map_err(|e| DatasetError::io(path, e))
}

/// Lines with their 1-based numbers; a UTF-8 byte-order mark is skipped,
/// trailing blank lines are dropped (files often end with one), a blank line
/// before the last box is an error.
fn numbered_lines<'a>(
    path: &'a Path,
    text: &'a str,
) -> impl Iterator<Item = Result<(usize, &'a str), DatasetError>> + 'a {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    text.trim_end().lines().enumerate().map(move |(i, l)| {
        let l = l.trim();
        if l.is_empty() {
            Err(DatasetError::parse(path, i + 1, "empty line"))
        } else {
            Ok((i + 1, l))
        }
    })
}

/// One `x,y,w,h` box per line (comma, tab or space separated) of the text of `path`:
/// trailing blank lines are dropped, a blank line before the last box is an error
/// naming the line. The one parser of box lines (ground truths and result files).
pub fn parse_boxes(path: &Path, text: &str) -> Result<Vec<BBox>, DatasetError> {
    numbered_lines(path, text)
        .map(|r| {
            let (n, l) = r?;
            l.parse::<BBox>()
                .map_err(|e| DatasetError::parse(path, n, e.0))
        })
        .collect()
}

/// Reads a box file (`x,y,w,h` per line, comma, tab or space separated), such as a
/// ground truth or a result file; an empty file is an error. Errors name the file and line.
pub fn read_boxes(path: &Path) -> Result<Vec<BBox>, DatasetError> {
    let boxes = parse_boxes(path, &read_text(path)?)?;
    if boxes.is_empty() {
        return Err(DatasetError::parse(path, 1, "no boxes in file"));
    }
    Ok(boxes)
}

/// The box on the first line of `path` (a ground truth whose first line gives
/// the first frame's box), reading nothing past that line: later lines may be
/// anything (UAV123 marks absent frames with `NaN` boxes). A UTF-8 byte-order
/// mark is skipped. Errors name the file and line 1.
pub fn read_first_box(path: &Path) -> Result<BBox, DatasetError> {
    use std::io::{BufRead, Read};
    let f = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut line = Vec::new();
    // a first line longer than 64 KB is not a box
    std::io::BufReader::new(f)
        .take(65_536)
        .read_until(b'\n', &mut line)
        .map_err(|e| DatasetError::io(path, e))?;
    let text = std::str::from_utf8(&line)
        .map_err(|_| DatasetError::parse(path, 1, "the first line is not UTF-8 text"))?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text).trim();
    if text.is_empty() {
        return Err(DatasetError::parse(path, 1, "no box on the first line"));
    }
    text.parse::<BBox>()
        .map_err(|e| DatasetError::parse(path, 1, e.0))
}

fn parse_flag(path: &Path, line: usize, token: &str) -> Result<bool, DatasetError> {
    match token {
        "0" => Ok(false),
        "1" => Ok(true),
        other => Err(DatasetError::parse(
            path,
            line,
            format!("expected a 0/1 flag, found {other:?}"),
        )),
    }
}

/// 0/1 flags separated by commas, spaces or newlines (one per line as in the
/// annotation-only LaSOT layout, or all on one comma-separated line as in
/// LaSOT's `full_occlusion.txt`).
pub(crate) fn parse_flags(path: &Path, text: &str) -> Result<Vec<bool>, DatasetError> {
    let mut flags = Vec::with_capacity(text.len() / 2);
    for (i, line) in text.lines().enumerate() {
        for token in line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|t| !t.is_empty())
        {
            flags.push(parse_flag(path, i + 1, token)?);
        }
    }
    Ok(flags)
}

pub(crate) fn read_flags(path: &Path) -> Result<Vec<bool>, DatasetError> {
    parse_flags(path, &read_text(path)?)
}

/// Checks that a per-frame list has one entry per box.
pub(crate) fn check_len(
    path: &Path,
    what: &str,
    expected: usize,
    found: usize,
) -> Result<(), DatasetError> {
    if expected == found {
        Ok(())
    } else {
        Err(DatasetError::LengthMismatch {
            path: path.to_path_buf(),
            what: what.into(),
            expected,
            found,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_with_separators_and_trailing_blank_lines() {
        let p = Path::new("gt.txt");
        let b = parse_boxes(p, "1,2,3,4\n5\t6\t7\t8\r\n9 10 11 12\n\n\n").unwrap();
        assert_eq!(
            b,
            vec![
                BBox::new(1., 2., 3., 4.),
                BBox::new(5., 6., 7., 8.),
                BBox::new(9., 10., 11., 12.)
            ]
        );
    }

    #[test]
    fn box_errors_name_file_and_line() {
        let p = Path::new("seq/gt.txt");
        let e = parse_boxes(p, "1,2,3,4\n1,2,3\n").unwrap_err().to_string();
        assert!(
            e.starts_with("seq/gt.txt:2:") && e.contains("found 3"),
            "{e}"
        );
        let e = parse_boxes(p, "1,2,3,4\n1,2,x,4\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("seq/gt.txt:2:") && e.contains("\"x\""), "{e}");
        let e = parse_boxes(p, "1,2,3,4\n1,2,3,4\n1,NaN,3,4\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("seq/gt.txt:3:") && e.contains("finite"),
            "{e}"
        );
        let e = parse_boxes(p, "1,2,3,4\n\n1,2,3,4\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("seq/gt.txt:2: empty line"), "{e}");
    }

    #[test]
    fn a_byte_order_mark_is_skipped() {
        let p = Path::new("gt.txt");
        let b = parse_boxes(p, "\u{feff}1,2,3,4\n5,6,7,8\n").unwrap();
        assert_eq!(b[0], BBox::new(1., 2., 3., 4.));
    }

    #[test]
    fn the_first_box_alone_is_read() {
        let dir = std::env::temp_dir().join(format!("samosa-first-box-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("gt.txt");
        std::fs::write(&p, "\u{feff}10,20,30,40\nNaN,NaN,NaN,NaN\n").unwrap();
        assert_eq!(read_first_box(&p).unwrap(), BBox::new(10., 20., 30., 40.));
        std::fs::write(&p, "\n1,2,3,4\n").unwrap();
        let e = read_first_box(&p).unwrap_err().to_string();
        assert!(e.contains("gt.txt:1: no box on the first line"), "{e}");
        std::fs::write(&p, "1,2,x,4\n").unwrap();
        let e = read_first_box(&p).unwrap_err().to_string();
        assert!(e.contains("gt.txt:1:") && e.contains("\"x\""), "{e}");
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn flags_one_per_line_or_comma_separated() {
        let p = Path::new("f.txt");
        assert_eq!(
            parse_flags(p, "0\n1\n0\n").unwrap(),
            vec![false, true, false]
        );
        assert_eq!(
            parse_flags(p, "0,1,1,0").unwrap(),
            vec![false, true, true, false]
        );
        let e = parse_flags(p, "0\n1\n2\n").unwrap_err().to_string();
        assert!(e.starts_with("f.txt:3:") && e.contains("\"2\""), "{e}");
    }
}
