//! Fuzzing the COCO RLE decoder with the crafted strings of
//! `tests/corpus/coco_rle/` and text mutations. No input may panic or allocate
//! more than the mask it is decoded into; every string accepted decodes to a mask
//! that encodes back to an equivalent string (the same mask).

use samosa_datasets::{coco_rle_decode, coco_rle_encode};
use samosa_fuzz::{mutate_text, sync_corpus, Fuzzer};

const W: usize = 23;
const H: usize = 17;

fn crafted() -> Vec<(&'static str, Vec<u8>)> {
    let mask: Vec<bool> = (0..W * H).map(|i| (i * 31 % 7) < 3).collect();
    let blob: Vec<bool> = (0..W * H)
        .map(|i| (4..12).contains(&(i % W)) && (3..9).contains(&(i / W)))
        .collect();
    vec![
        ("stripes.txt", coco_rle_encode(&mask, W, H).into_bytes()),
        ("blob.txt", coco_rle_encode(&blob, W, H).into_bytes()),
        (
            "empty_mask.txt",
            coco_rle_encode(&vec![false; W * H], W, H).into_bytes(),
        ),
        (
            "full_mask.txt",
            coco_rle_encode(&vec![true; W * H], W, H).into_bytes(),
        ),
        ("long_run.txt", b"ooooooooooooo1".to_vec()),
        ("negative_delta.txt", b"1111Y".to_vec()),
    ]
}

#[test]
fn fuzz_coco_rle() {
    let seeds: Vec<Vec<u8>> = sync_corpus("coco_rle", &crafted())
        .into_iter()
        .map(|(_, b)| b)
        .collect();
    let tokens = ["0", "1", "o", "O", "_", "`", "\\", "Y", "?"];
    let report = Fuzzer::new("coco_rle", 100_000).run_with(
        &seeds,
        |rng, seed| mutate_text(rng, &String::from_utf8_lossy(seed), &tokens),
        |input, _| {
            let Ok(text) = std::str::from_utf8(input) else {
                return false;
            };
            match coco_rle_decode(text, W, H, "fuzz.json") {
                Ok(mask) => {
                    assert_eq!(mask.len(), W * H);
                    let again = coco_rle_encode(&mask, W, H);
                    assert_eq!(coco_rle_decode(&again, W, H, "again").unwrap(), mask);
                    true
                }
                Err(e) => {
                    assert!(e.to_string().contains("fuzz.json"), "{e}");
                    false
                }
            }
        },
    );
    assert_eq!(report.crashes, 0);
}
