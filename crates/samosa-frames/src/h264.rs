//! The bits of H.264 stream syntax a demuxer needs: AVCC (length-prefixed)
//! samples to Annex B (start-code) NAL units, and the SPS profile.

const START_CODE: [u8; 4] = [0, 0, 0, 1];

/// Appends each NAL unit of an AVCC sample (NALs prefixed by a big-endian
/// length of `length_size` bytes, 1 to 4) to `out` with an Annex B start
/// code. Errors with a description when a length runs past the sample.
pub(crate) fn avcc_to_annex_b(
    sample: &[u8],
    length_size: usize,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    let mut rest = sample;
    while !rest.is_empty() {
        if rest.len() < length_size {
            return Err(format!(
                "{} trailing bytes, shorter than a NAL length field of {length_size} bytes",
                rest.len()
            ));
        }
        let (len_bytes, tail) = rest.split_at(length_size);
        let len = len_bytes.iter().fold(0usize, |n, &b| (n << 8) | b as usize);
        if len > tail.len() {
            return Err(format!(
                "a NAL unit of {len} bytes but only {} bytes left in the sample",
                tail.len()
            ));
        }
        let (nal, next) = tail.split_at(len);
        out.extend_from_slice(&START_CODE);
        out.extend_from_slice(nal);
        rest = next;
    }
    Ok(())
}

/// Appends one parameter-set NAL unit with a start code.
pub(crate) fn push_nal(nal: &[u8], out: &mut Vec<u8>) {
    out.extend_from_slice(&START_CODE);
    out.extend_from_slice(nal);
}

/// `profile_idc` of an SPS NAL unit (header byte included): 66 Baseline,
/// 77 Main, 100 High, ...
pub(crate) fn sps_profile_idc(sps: &[u8]) -> Option<u8> {
    (sps.first()? & 0x1F == 7).then(|| sps.get(1).copied())?
}

/// The profile's name, for messages.
pub(crate) fn profile_name(profile_idc: u8) -> String {
    match profile_idc {
        66 => "Baseline".into(),
        77 => "Main".into(),
        88 => "Extended".into(),
        100 => "High".into(),
        110 => "High 10".into(),
        122 => "High 4:2:2".into(),
        244 => "High 4:4:4".into(),
        p => format!("profile_idc {p}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn avcc_lengths_become_start_codes() {
        let sample = [0, 0, 0, 2, 0x65, 0xAA, 0, 0, 0, 1, 0x41];
        let mut out = Vec::new();
        avcc_to_annex_b(&sample, 4, &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 1, 0x65, 0xAA, 0, 0, 0, 1, 0x41]);

        let mut out = Vec::new();
        avcc_to_annex_b(&[0, 1, 0x41, 0, 2, 0x01, 0x02], 2, &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 1, 0x41, 0, 0, 0, 1, 0x01, 0x02]);
    }

    #[test]
    fn truncated_avcc_sample_is_an_error() {
        let mut out = Vec::new();
        let err = avcc_to_annex_b(&[0, 0, 0, 9, 0x65], 4, &mut out).unwrap_err();
        assert!(err.contains("9 bytes") && err.contains("only 1"), "{err}");
        let err = avcc_to_annex_b(&[0, 0], 4, &mut out).unwrap_err();
        assert!(err.contains("2 trailing bytes"), "{err}");
    }

    #[test]
    fn sps_profile() {
        assert_eq!(sps_profile_idc(&[0x67, 100, 0, 30]), Some(100));
        assert_eq!(sps_profile_idc(&[0x67, 66]), Some(66));
        assert_eq!(sps_profile_idc(&[0x68, 66]), None); // a PPS
        assert_eq!(sps_profile_idc(&[]), None);
        assert_eq!(profile_name(100), "High");
    }
}
