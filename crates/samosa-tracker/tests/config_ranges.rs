//! The method configuration refuses values outside their ranges, all at once,
//! from `--set`, from a file (TOML `nan` included) and in code; and a fuzz
//! target over configuration files and overrides (`tests/corpus/config/`).

use samosa_fuzz::{mutate_text, sync_corpus, Fuzzer, Rng};
use samosa_tracker::{ConfigError, MethodConfig, PRESETS};

fn set(overrides: &[&str]) -> Result<MethodConfig, ConfigError> {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    MethodConfig::resolve_text(None, Some("samosa"), None, &o)
}

#[test]
fn the_issue_s_values_are_refused_together() {
    let e = set(&[
        "selection.alpha=-1",
        "tamb.num_memories=0",
        "tamb.candidates=0",
        "edrm.prototype_len=0",
        "tamb.first_lag=0",
        "edrm.sigma_s=0",
        "edrm.tau_s=nan",
    ])
    .unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("7 invalid values"), "{msg}");
    assert!(
        msg.contains("--set edrm.tau_s=nan"),
        "names where the values came from: {msg}"
    );
    for key in [
        "selection.alpha = -1",
        "tamb.first_lag = 0",
        "edrm.tau_s = NaN",
    ] {
        assert!(msg.contains(key), "{msg}");
    }
}

#[test]
fn toml_nan_and_inf_in_a_file_are_refused_like_nan_on_the_command_line() {
    let e = MethodConfig::resolve_text(
        None,
        None,
        Some((
            "ablation.toml",
            "preset = \"samosa\"\n[edrm]\ntau_s = nan\n[selection]\ngamma = inf\n",
        )),
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("ablation.toml")
            && e.contains("edrm.tau_s = NaN")
            && e.contains("selection.gamma = inf"),
        "{e}"
    );
    assert!(set(&["edrm.tau_s=NaN"]).is_err());
    assert!(set(&["mp.context_len=-1"]).is_err());
}

#[test]
fn edges_of_the_ranges() {
    set(&[
        "tamb.mu_m=0",
        "edrm.sigma_mask_iou=0",
        "mp.clear_below_iou=1",
        "selection.alpha=0",
    ])
    .unwrap();
    assert!(set(&["mp.clear_below_iou=1.5"]).is_err());
    assert!(set(&["samurai.memory.candidates=0"])
        .unwrap_err()
        .to_string()
        .contains("samurai.memory.candidates = 0"));
    assert!(set(&["a.b.c.d.e.f.g.h.i=1"])
        .unwrap_err()
        .to_string()
        .contains("levels"));
}

fn crafted() -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = PRESETS
        .iter()
        .map(|p| {
            (
                format!("preset_{p}.toml"),
                MethodConfig::preset(p).unwrap().to_toml().into_bytes(),
            )
        })
        .collect();
    for (name, text) in [
        (
            "nan_threshold.toml",
            "preset = \"samosa\"\n[edrm]\ntau_s = nan\n",
        ),
        (
            "zero_counts.toml",
            "[tamb]\ncandidates = 0\nnum_memories = 0\n[edrm]\nprototype_len = 0\n",
        ),
        ("negative_count.toml", "[tamb]\ncandidates = -3\n"),
        (
            "huge_integer.toml",
            "[tamb]\ncandidates = 99999999999999999999\n",
        ),
        ("wrong_type.toml", "[selection]\nalpha = \"high\"\n"),
        ("unknown_key.toml", "[edrm]\nsigma_z = 0.2\n"),
        (
            "nested_inline.toml",
            "x = [[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]\n",
        ),
    ] {
        out.push((name.to_string(), text.as_bytes().to_vec()));
    }
    out
}

#[test]
fn fuzz_method_configuration() {
    let crafted = crafted();
    let refs: Vec<(&str, Vec<u8>)> = crafted
        .iter()
        .map(|(n, b)| (n.as_str(), b.clone()))
        .collect();
    let seeds: Vec<Vec<u8>> = sync_corpus("config", &refs)
        .into_iter()
        .map(|(_, b)| b)
        .collect();
    let keys = [
        "alpha",
        "tau_s",
        "sigma_s",
        "candidates",
        "num_memories",
        "first_lag",
        "prototype_len",
        "context_len",
        "mu_obj",
        "kf_score_weight",
        "backend",
        "preset",
        "method",
        "[edrm]",
        "[tamb]",
        "[samurai.memory]",
        "nan",
        "inf",
        "true",
        "\"samosa_b\"",
        "=",
        "[",
        "]",
        "{",
        "}",
    ];
    let report = Fuzzer::new("toml_configuration", 60_000).run_with(
        &seeds,
        |rng, seed| mutate_text(rng, &String::from_utf8_lossy(seed), &keys),
        |input, rng: &mut Rng| {
            let text = String::from_utf8_lossy(input);
            let overrides: Vec<String> = (0..rng.below(3))
                .map(|_| {
                    let key = rng.pick(&[
                        "edrm.tau_s",
                        "tamb.candidates",
                        "selection.alpha",
                        "mp.context_len",
                        "samurai.kf_score_weight",
                        "modules.tamb",
                        "edrm.detection",
                        "x.y",
                    ]);
                    let value = rng.pick(&samosa_fuzz::INTERESTING_NUMBERS);
                    format!("{key}={value}")
                })
                .collect();
            match MethodConfig::resolve_text(None, None, Some(("fuzz.toml", &text)), &overrides) {
                Ok(c) => {
                    c.validate().expect("a resolved configuration is valid");
                    let again = MethodConfig::resolve_text(
                        None,
                        None,
                        Some(("again.toml", &c.to_toml())),
                        &[],
                    )
                    .expect("the printed configuration reads back");
                    assert_eq!(again, c);
                    true
                }
                Err(e) => {
                    assert!(!e.to_string().is_empty());
                    false
                }
            }
        },
    );
    assert_eq!(report.crashes, 0);
}

#[test]
fn huge_counts_are_refused_with_their_range() {
    for (o, expect) in [
        (
            "tamb.candidates=9223372036854775807",
            "tamb.candidates = 9223372036854775807: must be in 1 ..= 1000",
        ),
        (
            "tamb.num_memories=1000000000",
            "tamb.num_memories = 1000000000: must be in 1 ..= 1000",
        ),
        (
            "mp.context_len=100000",
            "mp.context_len = 100000: must be in 1 ..= 1000",
        ),
        (
            "tamb.min_frame=100000000",
            "tamb.min_frame = 100000000: must be in 1 ..= 10000000",
        ),
    ] {
        let e = set(&[o]).unwrap_err().to_string();
        assert!(e.contains(expect), "{o}: {e}");
    }
    // beyond what TOML holds: said so, not "invalid type: string"
    let e = set(&["tamb.candidates=9223372036854775808"])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"9223372036854775808\" is not a number a configuration can hold"),
        "{e}"
    );
    // a 300-digit number is shown cut
    let long = format!("tamb.candidates={}", "9".repeat(300));
    let e = set(&[&long]).unwrap_err().to_string();
    assert!(e.len() < 400 && e.contains("(300 characters)"), "{e}");
}

#[test]
fn preset_and_method_through_set_choose_the_base() {
    let c = MethodConfig::resolve_text(None, None, None, &["preset=samosa_b".into()]).unwrap();
    assert_eq!(c.preset, "samosa_b");
    assert_eq!(c, MethodConfig::preset("samosa_b").unwrap());
    // --set method=samurai with preset samosa is refused as --method is
    let e = set(&["method=samurai"]).unwrap_err().to_string();
    assert_eq!(
        e,
        "--set method=samurai samurai does not match preset 'samosa' (a samosa preset)"
    );
    let c = MethodConfig::resolve_text(None, None, None, &["method=samurai".into()]).unwrap();
    assert_eq!(c, MethodConfig::preset("samurai").unwrap());
    let e = set(&["method=fast"]).unwrap_err().to_string();
    assert!(
        e.contains("must be one of \"sam2.1\", \"samurai\", \"samosa\""),
        "{e}"
    );
    // two command-line choices must agree
    let e = MethodConfig::resolve_text(None, Some("samosa"), None, &["preset=samosa_b".into()])
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "--set preset=samosa_b: preset samosa_b disagrees with --preset samosa"
    );
    // a file's method is checked against its preset, and the command line beats the file
    let file = Some(("a.toml", "preset = \"samosa\"\nmethod = \"samurai\"\n"));
    let e = MethodConfig::resolve_text(None, None, file, &[])
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "a.toml: method = samurai does not match preset 'samosa' (a samosa preset)"
    );
    let file = Some(("b.toml", "preset = \"samosa\"\n"));
    let c = MethodConfig::resolve_text(None, None, file, &["preset=samosa_b".into()]).unwrap();
    assert_eq!(c.preset, "samosa_b");
}
