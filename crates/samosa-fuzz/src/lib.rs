//! Fuzzing that runs in the normal test suite: seeded mutations of a corpus,
//! a fixed number of inputs per target (deterministic, so a failure reproduces
//! with the same seed), panics caught and counted, the crashing input saved.
//!
//! ```
//! use samosa_fuzz::{Fuzzer, Rng};
//! let corpus = vec![b"1,2,3,4".to_vec()];
//! let report = Fuzzer::new("doc", 200).run(&corpus, |input, _rng| {
//!     std::str::from_utf8(input).is_ok_and(|s| s.split(',').count() == 4)
//! });
//! assert_eq!(report.crashes, 0);
//! ```
//!
//! `SAMOSA_FUZZ_SCALE` multiplies every target's number of inputs (e.g. `10`
//! for a longer local run); `SAMOSA_FUZZ_SEED` changes the seed.

#![deny(missing_docs)]
#![forbid(unsafe_code)]

mod mutate;

pub use mutate::{mutate_bytes, mutate_text, INTERESTING_NUMBERS};

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// splitmix64: small, fast, deterministic.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64) < p
    }
    /// One element of a non-empty slice.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// What a fuzz run did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Report {
    /// The target's name.
    pub target: String,
    /// Inputs tried (corpus entries included).
    pub inputs: usize,
    /// Inputs the target accepted (parsed as valid); the rest it refused.
    pub accepted: usize,
    /// Inputs whose run panicked.
    pub crashes: usize,
    /// The longest one input took.
    pub slowest: Duration,
}

/// One fuzz target: a name, a number of inputs and a seed.
#[derive(Debug, Clone)]
pub struct Fuzzer {
    name: String,
    iterations: usize,
    seed: u64,
    budget: Option<Duration>,
}

impl Fuzzer {
    /// `iterations` mutated inputs (times `SAMOSA_FUZZ_SCALE`) for target `name`.
    pub fn new(name: &str, iterations: usize) -> Self {
        let scale: f64 = std::env::var("SAMOSA_FUZZ_SCALE")
            .ok()
            .and_then(|s| s.parse().ok())
            .filter(|s: &f64| s.is_finite() && *s > 0.0)
            .unwrap_or(1.0);
        let seed = std::env::var("SAMOSA_FUZZ_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0x5A05_A000_u64);
        Self {
            name: name.to_string(),
            iterations: ((iterations as f64) * scale).round().max(1.0) as usize,
            seed: seed ^ name.bytes().fold(0u64, |h, b| h.rotate_left(7) ^ b as u64),
            budget: None,
        }
    }

    /// Treats an input that runs longer than `budget` as a hang: the input
    /// is saved (as for a crash) and the process aborts, so a target that
    /// loops forever fails its test instead of stalling it.
    pub fn with_time_budget(mut self, budget: Duration) -> Self {
        self.budget = Some(budget);
        self
    }

    /// Runs `target` on every corpus entry, then on mutations of them
    /// ([`mutate_bytes`], with splices between entries); `target` says whether it
    /// accepted the input as valid. Prints the count of
    /// inputs and crashes; crashing inputs are saved under the system's temp
    /// folder (`samosa-fuzz-crashes/`) for reproduction.
    pub fn run(&self, corpus: &[Vec<u8>], target: impl Fn(&[u8], &mut Rng) -> bool) -> Report {
        self.run_with(corpus, |rng, seed| mutate_bytes(rng, seed, corpus), target)
    }

    /// Like [`Fuzzer::run`], with its own mutator `mutator(rng, seed input)`.
    pub fn run_with(
        &self,
        corpus: &[Vec<u8>],
        mut mutator: impl FnMut(&mut Rng, &[u8]) -> Vec<u8>,
        target: impl Fn(&[u8], &mut Rng) -> bool,
    ) -> Report {
        assert!(
            !corpus.is_empty(),
            "fuzz target {} has an empty corpus",
            self.name
        );
        let mut rng = Rng::new(self.seed);
        let start = Instant::now();
        let watched = self
            .budget
            .map(|budget| Watchdog::start(&self.name, budget));
        let mut slowest = Duration::ZERO;
        let mut crashes = 0usize;
        let mut inputs = 0usize;
        let mut accepted = 0usize;
        let total = corpus.len() + self.iterations;
        for i in 0..total {
            let input = if i < corpus.len() {
                corpus[i].clone()
            } else {
                let seed = rng.pick(corpus).clone();
                mutator(&mut rng, &seed)
            };
            let mut local = Rng::new(rng.next_u64());
            inputs += 1;
            if let Some(w) = &watched {
                w.begin(i, &input);
            }
            let began = Instant::now();
            let outcome = catch_unwind(AssertUnwindSafe(|| target(&input, &mut local)));
            slowest = slowest.max(began.elapsed());
            if let Some(w) = &watched {
                w.end();
            }
            if let Ok(true) = outcome {
                accepted += 1;
            }
            if outcome.is_err() {
                crashes += 1;
                let path = save_crash(&self.name, i, &input);
                eprintln!(
                    "fuzz {}: input {i} panicked; saved to {}",
                    self.name,
                    path.map_or("(not saved)".into(), |p| p.display().to_string())
                );
            }
        }
        if let Some(w) = watched {
            w.stop();
        }
        println!(
            "fuzz {}: {inputs} inputs tried, {accepted} accepted, {crashes} crashes, \
             slowest input {:.1} ms ({:.1} s)",
            self.name,
            slowest.as_secs_f64() * 1e3,
            start.elapsed().as_secs_f64()
        );
        Report {
            target: self.name.clone(),
            inputs,
            accepted,
            crashes,
            slowest,
        }
    }
}

/// The input being run and since when; `None` between inputs.
type Running = Option<(usize, Instant, Vec<u8>)>;

/// A thread that aborts the process when one input outlives the budget.
struct Watchdog {
    running: Arc<Mutex<Running>>,
    done: Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<()>,
}

impl Watchdog {
    fn start(name: &str, budget: Duration) -> Self {
        let running: Arc<Mutex<Running>> = Arc::default();
        let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (r, d, name) = (running.clone(), done.clone(), name.to_string());
        let thread = std::thread::spawn(move || {
            while !d.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20).min(budget));
                let guard = r.lock().unwrap_or_else(|e| e.into_inner());
                if let Some((i, since, input)) = guard.as_ref() {
                    if since.elapsed() > budget {
                        let path = save_crash(&format!("{name}-hang"), *i, input);
                        eprintln!(
                            "fuzz {name}: input {i} ran longer than {:.1} s (a hang); saved to {}",
                            budget.as_secs_f64(),
                            path.map_or("(not saved)".into(), |p| p.display().to_string())
                        );
                        std::process::abort();
                    }
                }
            }
        });
        Self {
            running,
            done,
            thread,
        }
    }

    fn begin(&self, i: usize, input: &[u8]) {
        *self.running.lock().unwrap_or_else(|e| e.into_inner()) =
            Some((i, Instant::now(), input.to_vec()));
    }

    fn end(&self) {
        *self.running.lock().unwrap_or_else(|e| e.into_inner()) = None;
    }

    fn stop(self) {
        self.done.store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = self.thread.join();
    }
}

/// `tests/corpus/<kind>` at the workspace root: the crafted inputs, a few KB each.
pub fn corpus_dir(kind: &str) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/corpus")
        .join(kind)
}

/// Compares crafted inputs with their committed copies in [`corpus_dir`]`(kind)`
/// (so the corpus cannot drift from the code that describes it); with
/// `SAMOSA_WRITE_CORPUS=1` writes them instead. Returns every file of the
/// folder (the committed corpus, which may hold more than `crafted`).
pub fn sync_corpus(kind: &str, crafted: &[(&str, Vec<u8>)]) -> Vec<(String, Vec<u8>)> {
    let dir = corpus_dir(kind);
    let write = std::env::var("SAMOSA_WRITE_CORPUS").is_ok_and(|v| v == "1");
    if write {
        std::fs::create_dir_all(&dir).expect("create the corpus folder");
    }
    for (name, bytes) in crafted {
        let p = dir.join(name);
        if write {
            std::fs::write(&p, bytes).expect("write a corpus file");
        } else {
            let on_disk = std::fs::read(&p).unwrap_or_else(|e| {
                panic!(
                    "{}: {e}; regenerate the corpus with SAMOSA_WRITE_CORPUS=1",
                    p.display()
                )
            });
            assert!(
                on_disk == *bytes,
                "{} differs from what the test crafts; regenerate with SAMOSA_WRITE_CORPUS=1",
                p.display()
            );
        }
    }
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .expect("the corpus folder")
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            (name, std::fs::read(e.path()).expect("read a corpus file"))
        })
        .collect();
    files.sort();
    files
}

fn save_crash(name: &str, i: usize, input: &[u8]) -> Option<PathBuf> {
    let dir = std::env::temp_dir().join("samosa-fuzz-crashes");
    std::fs::create_dir_all(&dir).ok()?;
    let p = dir.join(format!("{name}-{i}.bin"));
    std::fs::write(&p, input).ok()?;
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_is_deterministic_and_spread() {
        let mut a = Rng::new(1);
        let mut b = Rng::new(1);
        let xs: Vec<u64> = (0..8).map(|_| a.next_u64()).collect();
        let ys: Vec<u64> = (0..8).map(|_| b.next_u64()).collect();
        assert_eq!(xs, ys);
        let mut counts = [0usize; 4];
        for _ in 0..4000 {
            counts[a.below(4)] += 1;
        }
        assert!(counts.iter().all(|&c| c > 800), "{counts:?}");
    }

    #[test]
    fn panics_are_counted_not_propagated() {
        let corpus = vec![vec![1u8, 2, 3]];
        let r = Fuzzer::new("self-test", 50).run(&corpus, |input, _| {
            if input.len() > 3 {
                panic!("long input");
            }
            true
        });
        assert!(r.crashes > 0 && r.inputs >= 51, "{r:?}");
    }
}
