//! `samosa bench`: per-frame latency of a method on your checkpoint and frames,
//! per part of the track step, and memory (the process's peak and the bank's size
//! after the warm-up and at the end). The frames are looped, so a short clip
//! measures a long run.

use crate::stdout::outln;
use crate::track::{Input, InputArgs};
use crate::tracker_args::TrackerArgs;
use anyhow::{Context, Result};
use samosa_tracker::StepTimes;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    tracker: TrackerArgs,
    #[command(flatten)]
    input: InputArgs,
    /// Tracked frames to time (the clip is looped).
    #[arg(long, default_value_t = 40)]
    steps: usize,
    /// Frames not counted at the start: the attended memories fill during the first
    /// 15 (SAMOSA's archive of older frames takes longer; the memory lines give the
    /// bank's size).
    #[arg(long, default_value_t = 16)]
    warmup: usize,
    /// Times each module of the per-module table is run (the median is shown).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    module_repeats: u64,
    /// Do not time SAM 2.1 in turn with another method on the same frames (the
    /// ΔLatency line, the SAMOSA paper's column, is then not printed; with the
    /// baseline, the process's memory figures hold both trackers).
    #[arg(long)]
    no_baseline: bool,
}

/// One timed run: the step times after the warm-up, the products' FLOP, and
/// the memory once warm and at the end.
struct Timed {
    steps: Vec<StepTimes>,
    flops: u64,
    warm: MemoryNow,
    end: MemoryNow,
}

fn memory_now(tracker: &samosa_tracker::Tracker) -> MemoryNow {
    MemoryNow {
        process_mb: sam2_nn::kernels::process_memory_mb(),
        bank_frames: tracker.bank().len(),
        bank_mb: tracker.bank().tensor_bytes() as f64 / 1e6,
    }
}

/// Runs each of `trackers` (with its label) over the looped `frames`:
/// `warmup` frames, then `steps` timed. The trackers take turns frame by
/// frame, so a drift of the machine's speed (clock, a neighbour's load)
/// falls on all of them alike and their per-frame differences stay fair.
fn time_runs(
    trackers: &mut [(&str, samosa_tracker::Tracker)],
    frames: &[image::RgbImage],
    prompt: &sam2::FramePrompt,
    warmup: usize,
    steps: usize,
) -> Result<Vec<Timed>> {
    for (label, tracker) in trackers.iter_mut() {
        tracker
            .init(&frames[0], prompt)
            .with_context(|| format!("the first frame ({label})"))?;
    }
    let bar = indicatif::ProgressBar::new((warmup + steps) as u64);
    let mut runs: Vec<Timed> = trackers
        .iter()
        .map(|(_, t)| Timed {
            steps: Vec::with_capacity(steps),
            flops: 0,
            warm: memory_now(t),
            end: memory_now(t),
        })
        .collect();
    for i in 1..=warmup + steps {
        for ((label, tracker), run) in trackers.iter_mut().zip(&mut runs) {
            let before = sam2_nn::kernels::flop_count();
            let r = tracker
                .step(&frames[i % frames.len()])
                .with_context(|| format!("frame {i} ({label})"))?;
            if i == warmup {
                run.warm = memory_now(tracker);
            }
            if i > warmup {
                run.steps.push(r.times);
                run.flops += sam2_nn::kernels::flop_count() - before;
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    for ((_, tracker), run) in trackers.iter().zip(&mut runs) {
        run.end = memory_now(tracker);
    }
    Ok(runs)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(args.steps > 0, "--steps must be positive");
    let method = args.tracker.method_config()?;
    let Input {
        path,
        mut source,
        prompt,
        ..
    } = args.input.open()?;
    let mut frames = Vec::new();
    while let Some(f) = source.next_frame()? {
        frames.push(f.image);
        // a short loop keeps the frames' own memory out of the figures
        if frames.len() > args.steps.min(24) {
            break;
        }
    }
    anyhow::ensure!(!frames.is_empty(), "{}: no frames", path.display());
    let model = args.tracker.load_model()?;
    let mut trackers = vec![(method.method.name(), args.tracker.build(&model, None)?)];
    let baseline = method.method != samosa_tracker::Method::Sam21 && !args.no_baseline;
    if baseline {
        let sam21 = samosa_tracker::MethodConfig::for_method(samosa_tracker::Method::Sam21);
        trackers.push(("sam2.1", args.tracker.build_method(&model, None, &sam21)?));
    }
    let mut runs = time_runs(&mut trackers, &frames, &prompt, args.warmup, args.steps)
        .with_context(|| path.display().to_string())?
        .into_iter();
    let Timed {
        steps: timed,
        flops,
        warm,
        end,
    } = runs.next().expect("one run per tracker");
    let part = |f: fn(&StepTimes) -> f64| median(timed.iter().map(f).collect());
    let total = part(|t| t.total());
    outln!(
        "{} (preset {}), {}, {}, {} frames after {} warm-up frames; medians:",
        method.method.name(),
        method.preset,
        model.config().name(),
        model.config().precision.name(),
        timed.len(),
        args.warmup
    );
    type Row = (&'static str, fn(&StepTimes) -> f64);
    let rows: [Row; 6] = [
        ("preprocess", |t| t.preprocess),
        ("image encoder", |t| t.image_encoder),
        ("memory attention + decoder", |t| {
            t.memory_attention_and_decoder
        }),
        ("policy (boxes, mask choice)", |t| t.policy),
        ("memory encoder", |t| t.memory_encoder),
        ("postprocess", |t| t.postprocess),
    ];
    outln!("| part | ms | share |\n|---|---:|---:|");
    for (name, f) in rows {
        let v = part(f);
        outln!("| {name} | {:.1} | {:.1}% |", 1e3 * v, 100.0 * v / total);
    }
    outln!(
        "| whole step | {:.1} | {:.2} frames/s |",
        1e3 * total,
        1.0 / total
    );
    let step_gflop = flops as f64 / timed.len() as f64 / 1e9;
    outln!(
        "products per step: {step_gflop:.0} GFLOP, {:.0} GFLOP/s over the whole step",
        step_gflop / total
    );
    outln!(
        "memory after the {} warm-up frames: {}\nmemory after all {} frames:     {}",
        args.warmup,
        warm,
        args.warmup + args.steps,
        end
    );
    if let Some(base) = runs.next() {
        // the medians of the per-frame differences: each pair ran back to back
        let delta = |f: fn(&StepTimes) -> f64| {
            median(
                timed
                    .iter()
                    .zip(&base.steps)
                    .map(|(m, b)| f(m) - f(b))
                    .collect(),
            )
        };
        let base_part = |f: fn(&StepTimes) -> f64| median(base.steps.iter().map(f).collect());
        outln!(
            "\n{} and sam2.1 in turn frame by frame (same frames, model, precision); medians:",
            method.method.name()
        );
        outln!(
            "| part | {} ms | sam2.1 ms | difference ms |\n|---|---:|---:|---:|",
            method.method.name()
        );
        for (name, f) in rows
            .into_iter()
            .chain([("whole step", StepTimes::total as _)])
        {
            outln!(
                "| {name} | {:.1} | {:.1} | {:+.1} |",
                1e3 * part(f),
                1e3 * base_part(f),
                1e3 * delta(f)
            );
        }
        outln!(
            "ΔLatency over sam2.1: {:+.1} ms per frame",
            1e3 * delta(StepTimes::total)
        );
    }
    let tracker = &trackers[0].1;
    module_table(&model, tracker, &frames[0], args.module_repeats as usize)?;
    Ok(())
}

/// What [`run`] reports of memory at one point of the run.
struct MemoryNow {
    /// The process's `(peak, current)` resident memory, where the OS tells it.
    process_mb: Option<(f64, f64)>,
    bank_frames: usize,
    bank_mb: f64,
}

impl std::fmt::Display for MemoryNow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some((peak, now)) = self.process_mb {
            write!(f, "process peak {peak:.0} MB, now {now:.0} MB; ")?;
        }
        write!(
            f,
            "memory bank {} frames, {:.1} MB of tensors",
            self.bank_frames, self.bank_mb
        )
    }
}

/// The model's modules once more on one frame, with SAM 2.1's choice of memories from
/// the bank as it is now: time, GFLOP of products, achieved rate, share.
fn module_table(
    model: &sam2::Sam2VideoModel,
    tracker: &samosa_tracker::Tracker,
    frame: &image::RgbImage,
    repeats: usize,
) -> Result<()> {
    use samosa_tracker::MemoryPolicy;
    let dev = model.image.no_mem_embed.device().clone();
    let bank = tracker.bank();
    let current = bank.unprompted().last().map_or(1, |r| r.frame_idx + 1);
    let sel = samosa_tracker::Sam21::new(7, 16, None).select(current, bank);
    let memories = sel
        .memories
        .iter()
        .filter_map(|&(f, t)| bank.get(f).map(|r| r.output.spatial_memory(t)))
        .collect::<sam2::Result<Vec<_>>>()?;
    let pointers: Vec<_> = sel
        .pointers
        .iter()
        .filter_map(|&f| {
            bank.get(f)
                .map(|r| r.output.pointer(current as i64 - f as i64))
        })
        .collect();
    let precision = model.config().precision;
    // the median of `repeats` runs; a GPU is synchronized around each, so that a
    // run's time is its own queued work's
    let measure = |f: &mut dyn FnMut() -> Result<()>| -> Result<(f64, f64)> {
        let c = sam2_nn::kernels::flop_count();
        let mut times = Vec::with_capacity(repeats);
        for _ in 0..repeats {
            dev.synchronize()?;
            let t = std::time::Instant::now();
            f()?;
            dev.synchronize()?;
            times.push(t.elapsed().as_secs_f64());
        }
        Ok((
            median(times),
            (sam2_nn::kernels::flop_count() - c) as f64 / 1e9 / repeats as f64,
        ))
    };
    let input = sam2::preprocess_frame(frame, model.config().image_size, &dev)?;
    let mut feats = None;
    let enc = measure(&mut || {
        feats = Some(model.image.encode_image(&input)?);
        Ok(())
    })?;
    let feats = feats.context("image features")?;
    let mut pix = None;
    let attn = measure(&mut || {
        pix = Some(sam2_nn::with_precision(precision, || {
            model.memory.condition(
                &feats.vision_features,
                &feats.vision_pos_enc,
                &sam2::MemoryQuery {
                    is_init: false,
                    memories: &memories,
                    pointers: &pointers,
                    num_frames: None,
                },
            )
        })?);
        Ok(())
    })?;
    let pix = pix.context("conditioned features")?;
    let no_prompt = sam2::Prompts {
        points: Some((
            candle_core::Tensor::zeros((1, 1, 2), candle_core::DType::F32, &dev)?,
            candle_core::Tensor::full(-1f32, (1, 1), &dev)?,
        )),
        ..Default::default()
    };
    let dec = measure(&mut || {
        model.image.decode(&pix, &feats, &no_prompt)?;
        Ok(())
    })?;
    let cand = model.candidates(&feats, None, &memories, &pointers, None)?;
    let mem = measure(&mut || {
        model.commit(&feats, &cand, 0, false, None)?;
        Ok(())
    })?;
    let total = enc.0 + attn.0 + dec.0 + mem.0;
    outln!(
        "\nmodules on one more frame ({} memories, {} pointers):",
        memories.len(),
        pointers.len()
    );
    outln!("| module | ms | GFLOP | GFLOP/s | share |\n|---|---:|---:|---:|---:|");
    for (name, (s, g)) in [
        ("image encoder", enc),
        ("memory attention", attn),
        ("mask decoder", dec),
        ("memory encoder", mem),
    ] {
        outln!(
            "| {name} | {:.1} | {g:.1} | {:.0} | {:.1}% |",
            1e3 * s,
            g / s,
            100.0 * s / total
        );
    }
    Ok(())
}
