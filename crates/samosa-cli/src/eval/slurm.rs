//! `samosa eval slurm`: a benchmark as a Slurm job array, task k of N running
//! `samosa eval run … --shard k/N` into the one results folder; and `samosa
//! eval status`: per shard, which sequences are done, partial or missing.
//!
//! Nothing is lost to a killed task: `eval run` writes each sequence's result
//! whole (a temporary file renamed) when the sequence ends, and skips complete
//! results when run again, so a task that is preempted, cancelled or loses its
//! node is simply run again (`--requeue` does it for preemption; `sbatch
//! --array=k SCRIPT` by hand). Shards are disjoint, so two tasks never write
//! the same file; the folder's `config.toml` is written here, before any task
//! starts, and every task checks its configuration against it.

use crate::stdout::outln;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args as ClapArgs;
use samosa_eval::{sequence_state, ResultFormat, SequenceState, Shard};

use super::{load, plan_run, DatasetArgs, RunArgs};

#[derive(ClapArgs)]
pub(super) struct SlurmArgs {
    /// Tasks in the job array; task k runs shard k/N (sequence i of the
    /// name-sorted list belongs to task i mod N).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    tasks: u32,
    /// Submit the script with sbatch and print the job id (without it the
    /// script is only written, to read or submit by hand).
    #[arg(long)]
    submit: bool,
    /// One more `#SBATCH` line, e.g. `--sbatch-arg=--partition=cpu`,
    /// `--sbatch-arg=--cpus-per-task=16`, `--sbatch-arg=--time=12:00:00`
    /// (repeatable; after ours, so it overrides them).
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
    /// Where to write the script [default: RESULTS/slurm/eval.sbatch].
    #[arg(long, value_name = "FILE")]
    script: Option<PathBuf>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(ClapArgs)]
pub(super) struct StatusArgs {
    #[command(flatten)]
    data: DatasetArgs,
    /// The results folder of `eval run` / `eval slurm`.
    #[arg(long)]
    results: PathBuf,
    /// Shards to report [default: the job's, from RESULTS/slurm/job.json; else 1].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    tasks: Option<u32>,
    /// The `--max-frames` the results were made with [default: the job's].
    #[arg(long, value_name = "N")]
    max_frames: Option<usize>,
    /// Name every sequence that is not done (else up to 10 per shard).
    #[arg(long)]
    list: bool,
}

/// The options of `eval slurm` that are not options of `eval run`, with
/// whether each takes a value.
const SLURM_ONLY: [(&str, bool); 4] = [
    ("--tasks", true),
    ("--submit", false),
    ("--sbatch-arg", true),
    ("--script", true),
];

/// The command line each task runs, from the one that ran `eval slurm`:
/// `argv` without the program name, e.g. `[--threads 4] eval slurm --tasks 8
/// --dataset …` → globals `[--threads, 4]` and the `eval run` arguments
/// `[--dataset, …]`.
#[derive(Debug, PartialEq, Eq)]
pub(super) struct TaskCommand {
    pub globals: Vec<String>,
    pub run_args: Vec<String>,
}

pub(super) fn task_command(argv: &[String]) -> Result<TaskCommand> {
    let eval = argv
        .iter()
        .position(|a| a == "eval")
        .context("not an `eval slurm` command line")?;
    let slurm = eval
        + 1
        + argv[eval + 1..]
            .iter()
            .position(|a| a == "slurm")
            .context("not an `eval slurm` command line")?;
    let mut globals: Vec<String> = argv[..eval].to_vec();
    globals.extend_from_slice(&argv[eval + 1..slurm]);
    let mut run_args = Vec::new();
    let mut rest = argv[slurm + 1..].iter();
    while let Some(a) = rest.next() {
        if a == "--" {
            run_args.push(a.clone());
            run_args.extend(rest.by_ref().cloned());
            break;
        }
        let name = a.split_once('=').map_or(a.as_str(), |(n, _)| n);
        if name == "--shard" {
            bail!(
                "--shard is set per task by `eval slurm` (task k runs k/N of --tasks N); \
                 drop it"
            );
        }
        match SLURM_ONLY.iter().find(|(n, _)| *n == name) {
            Some((_, takes_value)) => {
                if *takes_value && !a.contains('=') {
                    rest.next();
                }
            }
            None => run_args.push(a.clone()),
        }
    }
    Ok(TaskCommand { globals, run_args })
}

/// `s` quoted for a POSIX shell: as it is when it is plainly safe, else in
/// single quotes.
pub(super) fn shell_quote(s: &str) -> String {
    let safe = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,+@%".contains(c));
    if safe {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// What the script is made of.
pub(super) struct ScriptSpec<'a> {
    pub tasks: u32,
    pub exe: &'a Path,
    pub workdir: &'a Path,
    pub logs: &'a Path,
    pub results: &'a Path,
    pub job_name: String,
    pub command: &'a TaskCommand,
    pub sbatch_args: &'a [String],
}

/// The sbatch script: the array, a log per task (appended to when a task
/// runs again), requeue on preemption, the user's `#SBATCH` lines, then the
/// task's `eval run` on its shard with as many threads as Slurm gave it.
pub(super) fn script_text(s: &ScriptSpec<'_>) -> String {
    let n = s.tasks;
    let mut out = String::new();
    out.push_str("#!/bin/bash\n");
    out.push_str(&format!(
        "# written by `samosa eval slurm` (samosa {}): {n} tasks, task k runs\n\
         # `samosa eval run ... --shard k/{n}` into {}.\n\
         # A task run again skips the sequences it finished: resubmit this script, or\n\
         # one task with `sbatch --array=K {}`. `samosa eval status` says what is left.\n",
        env!("CARGO_PKG_VERSION"),
        s.results.display(),
        "THIS_SCRIPT"
    ));
    out.push_str(&format!("#SBATCH --job-name={}\n", s.job_name));
    out.push_str(&format!("#SBATCH --array=0-{}\n", n - 1));
    out.push_str(&format!(
        "#SBATCH --output={}/task-%A_%a.log\n",
        s.logs.display()
    ));
    out.push_str("#SBATCH --open-mode=append\n");
    out.push_str("#SBATCH --requeue\n");
    for a in s.sbatch_args {
        out.push_str(&format!("#SBATCH {a}\n"));
    }
    out.push_str("set -eu\n");
    out.push_str(&format!(
        "cd {}\n",
        shell_quote(&s.workdir.to_string_lossy())
    ));
    out.push_str(
        "if [ -n \"${SLURM_CPUS_PER_TASK:-}\" ]; then\n    \
         export RAYON_NUM_THREADS=\"$SLURM_CPUS_PER_TASK\"\nfi\n",
    );
    out.push_str("echo \"task $SLURM_ARRAY_TASK_ID of job $SLURM_ARRAY_JOB_ID on $(hostname) at $(date -Is)\"\n");
    let mut line = vec![shell_quote(&s.exe.to_string_lossy())];
    line.extend(s.command.globals.iter().map(|a| shell_quote(a)));
    line.push("eval".into());
    line.push("run".into());
    line.extend(s.command.run_args.iter().map(|a| shell_quote(a)));
    line.push("--shard".into());
    line.push(format!("\"$SLURM_ARRAY_TASK_ID/{n}\""));
    out.push_str(&format!("exec {}\n", line.join(" ")));
    out
}

/// A path for an `#SBATCH` line, which is split at white space and reads `%`
/// as a pattern: refused when it has either.
fn sbatch_path(p: &Path, what: &str) -> Result<()> {
    let s = p.to_string_lossy();
    if s.contains(char::is_whitespace) || s.contains('%') || s.contains('"') {
        bail!(
            "{what} {} has a space, quote or %, which an #SBATCH line cannot hold: \
             use a results folder at a plainer path",
            p.display()
        );
    }
    Ok(())
}

/// The job's facts, kept beside the script for `eval status`.
#[derive(serde::Serialize, serde::Deserialize, Default)]
struct JobFile {
    tasks: u32,
    max_frames: Option<usize>,
    dataset: String,
    root: PathBuf,
    script: PathBuf,
    #[serde(default)]
    submitted: Vec<String>,
}

fn job_file(results: &Path) -> PathBuf {
    results.join("slurm").join("job.json")
}

fn read_job(results: &Path) -> Result<Option<JobFile>> {
    let path = job_file(results);
    let text = match samosa_io::read_text(&path, 1 << 20) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let job = serde_json::from_str(&text)
        .with_context(|| format!("{}: not the job file `eval slurm` writes", path.display()))?;
    Ok(Some(job))
}

fn write_job(results: &Path, job: &JobFile) -> Result<()> {
    let path = job_file(results);
    let tmp = path.with_extension("json.partial");
    std::fs::write(&tmp, serde_json::to_string_pretty(job)? + "\n")
        .and_then(|()| std::fs::rename(&tmp, &path))
        .with_context(|| format!("writing {}", path.display()))
}

pub(super) fn run(a: SlurmArgs) -> Result<()> {
    let argv: Vec<String> = std::env::args_os()
        .skip(1)
        .map(|a| {
            a.into_string()
                .map_err(|a| anyhow::anyhow!("argument {a:?} is not UTF-8"))
        })
        .collect::<Result<_>>()?;
    let command = task_command(&argv)?;
    for a in &a.sbatch_args {
        if a.contains(['\n', '\r']) || !a.starts_with('-') {
            bail!("--sbatch-arg {a:?}: expected one sbatch option such as --partition=cpu");
        }
    }
    // everything a task would find wrong, found now: options, dataset, frames,
    // the folder's configuration, the checkpoint (a named one is downloaded
    // once here, not by every task)
    let plan = plan_run(&a.run, Shard::ALL)?;
    a.run.tracker.ensure_checkpoint()?;
    std::fs::create_dir_all(&a.run.results)
        .with_context(|| format!("creating {}", a.run.results.display()))?;
    let results = a
        .run
        .results
        .canonicalize()
        .with_context(|| format!("{}", a.run.results.display()))?;
    if !results.join("config.toml").is_file() {
        a.run.tracker.echo_config(&results)?;
    }
    let logs = results.join("slurm");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    sbatch_path(&logs, "the log folder")?;
    let script = a.script.clone().unwrap_or_else(|| logs.join("eval.sbatch"));
    let workdir = std::env::current_dir().context("the current folder")?;
    let exe = std::env::current_exe().context("finding the samosa binary")?;
    let job_name = format!(
        "samosa-{}",
        results
            .file_name()
            .map(|n| n.to_string_lossy().replace(
                |c: char| !c.is_ascii_alphanumeric() && c != '-' && c != '_',
                "_"
            ))
            .unwrap_or_else(|| "eval".into())
    );
    let text = script_text(&ScriptSpec {
        tasks: a.tasks,
        exe: &exe,
        workdir: &workdir,
        logs: &logs,
        results: &results,
        job_name,
        command: &command,
        sbatch_args: &a.sbatch_args,
    })
    .replace("THIS_SCRIPT", &script.display().to_string());
    std::fs::write(&script, text).with_context(|| format!("writing {}", script.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755))
            .with_context(|| format!("{}", script.display()))?;
    }
    let mut job = read_job(&results)?.unwrap_or_default();
    job.tasks = a.tasks;
    job.max_frames = a.run.max_frames;
    job.dataset = a.run.data.dataset.name().to_string();
    job.root = a.run.data.root.clone();
    job.script = script.clone();
    let todo = plan.pending_total;
    outln!(
        "wrote {}: {} tasks over {} sequences of {} ({todo} without a complete result), \
         method {} (preset {}); logs in {}",
        script.display(),
        a.tasks,
        plan.seqs.len(),
        a.run.data.dataset,
        plan.method.method.name(),
        plan.method.preset,
        logs.display()
    );
    if a.submit {
        let out = std::process::Command::new("sbatch")
            .arg("--parsable")
            .arg(&script)
            .output();
        let out = match out {
            Ok(o) => o,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
                "sbatch is not on PATH (is this a Slurm login node?); the script is written: \
                 submit it with `sbatch {}` where Slurm is",
                script.display()
            ),
            Err(e) => return Err(e).context("running sbatch"),
        };
        if !out.status.success() {
            bail!(
                "sbatch refused {}: {}",
                script.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let stdout = String::from_utf8_lossy(&out.stdout);
        let id = stdout.trim().split(';').next().unwrap_or("").to_string();
        if id.is_empty() {
            bail!("sbatch printed no job id for {}", script.display());
        }
        job.submitted.push(id.clone());
        write_job(&results, &job)?;
        outln!("submitted job {id} ({} tasks)", a.tasks);
    } else {
        write_job(&results, &job)?;
        outln!("submit it with: sbatch {}", script.display());
    }
    outln!(
        "follow it with: samosa eval status --dataset {} --root {} --results {}",
        a.run.data.dataset,
        shell_quote(&a.run.data.root.to_string_lossy()),
        shell_quote(&a.run.results.to_string_lossy())
    );
    Ok(())
}

pub(super) fn status(a: StatusArgs) -> Result<()> {
    let job = read_job(&a.results)?;
    let tasks = a
        .tasks
        .or(job.as_ref().map(|j| j.tasks))
        .unwrap_or(1)
        .max(1) as usize;
    let max_frames = a.max_frames.or(job.as_ref().and_then(|j| j.max_frames));
    if !a.results.is_dir() {
        bail!("results folder {} does not exist", a.results.display());
    }
    let seqs: Vec<_> = load(&a.data)?
        .iter()
        .map(|s| super::run_loop::limit_frames(s, max_frames))
        .collect();
    let format = ResultFormat::for_dataset(a.data.dataset);
    let (mut done_all, mut not_done) = (0usize, Vec::new());
    outln!(
        "{}: {} sequences in {tasks} shards, results in {}",
        a.data.dataset,
        seqs.len(),
        a.results.display()
    );
    for index in 0..tasks {
        let shard = Shard {
            index,
            count: tasks,
        };
        let (mut done, mut partial, mut missing) = (0usize, Vec::new(), Vec::new());
        let in_shard = seqs.iter().enumerate().filter(|(k, _)| shard.contains(*k));
        for (_, s) in in_shard {
            match sequence_state(&a.results, &s.name, format, s.num_frames()) {
                SequenceState::Done => done += 1,
                SequenceState::Partial(why) => partial.push(format!("{} ({why})", s.name)),
                SequenceState::Missing => missing.push(s.name.clone()),
            }
        }
        let names = |v: &[String]| {
            let shown = if a.list { v.len() } else { v.len().min(10) };
            let mut s = v[..shown].join(", ");
            if shown < v.len() {
                s.push_str(&format!(", … {} more (--list names them)", v.len() - shown));
            }
            s
        };
        let mut line = format!("shard {shard}: {done} done");
        if !partial.is_empty() {
            line.push_str(&format!(", {} partial: {}", partial.len(), names(&partial)));
        }
        if !missing.is_empty() {
            line.push_str(&format!(", {} missing: {}", missing.len(), names(&missing)));
        }
        outln!("{line}");
        done_all += done;
        if !partial.is_empty() || !missing.is_empty() {
            not_done.push(index);
        }
    }
    let left = seqs.len() - done_all;
    if left == 0 {
        outln!("all {} sequences done", seqs.len());
        return Ok(());
    }
    let rerun = match job.as_ref() {
        Some(j) => format!(
            "sbatch --array={} {}",
            not_done
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(","),
            j.script.display()
        ),
        None => format!("samosa eval run ... --shard K/{tasks}"),
    };
    bail!(
        "{left} of {} sequences not done yet (a task still running, or one that stopped: \
         rerun it with `{rerun}`; finished sequences are skipped)",
        seqs.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn argv(s: &str) -> Vec<String> {
        s.split(' ').map(str::to_string).collect()
    }

    #[test]
    fn tasks_run_eval_run_with_every_option_but_slurms() {
        let c = task_command(&argv(
            "--threads 4 eval slurm --tasks 8 --dataset otb --submit --sbatch-arg \
             --partition=cpu --root data/OTB --sbatch-arg=--time=1:00:00 --script=x.sh \
             --results out --checkpoint tiny --set edrm.tau_s=0.7",
        ))
        .unwrap();
        assert_eq!(c.globals, ["--threads", "4"]);
        assert_eq!(
            c.run_args,
            argv(
                "--dataset otb --root data/OTB --results out --checkpoint tiny --set edrm.tau_s=0.7"
            )
        );
        let e = task_command(&argv("eval slurm --tasks 2 --shard 0/2 --dataset otb"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--shard is set per task"), "{e}");
        let e = task_command(&argv("eval slurm --tasks 2 --shard=0/2"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--shard"), "{e}");
    }

    #[test]
    fn the_script_quotes_what_a_shell_would_split() {
        assert_eq!(shell_quote("data/OTB"), "data/OTB");
        assert_eq!(shell_quote("my data"), "'my data'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote("$HOME"), "'$HOME'");
        assert_eq!(shell_quote(""), "''");
        let command = TaskCommand {
            globals: vec![],
            run_args: argv("--dataset otb --root"),
        };
        let mut command = command;
        command.run_args.push("/data/my OTB".into());
        let text = script_text(&ScriptSpec {
            tasks: 4,
            exe: Path::new("/opt/samosa/bin/samosa"),
            workdir: Path::new("/home/u/work"),
            logs: Path::new("/scratch/r/slurm"),
            results: Path::new("/scratch/r"),
            job_name: "samosa-r".into(),
            command: &command,
            sbatch_args: &["--partition=cpu".into()],
        });
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "#!/bin/bash");
        let sbatch: Vec<&str> = lines
            .iter()
            .copied()
            .filter(|l| l.starts_with("#SBATCH"))
            .collect();
        assert_eq!(
            sbatch,
            [
                "#SBATCH --job-name=samosa-r",
                "#SBATCH --array=0-3",
                "#SBATCH --output=/scratch/r/slurm/task-%A_%a.log",
                "#SBATCH --open-mode=append",
                "#SBATCH --requeue",
                "#SBATCH --partition=cpu",
            ]
        );
        // sbatch reads #SBATCH lines only before the first command
        let first_command = lines
            .iter()
            .position(|l| !l.starts_with('#') && !l.is_empty())
            .unwrap();
        assert!(
            lines[..first_command]
                .iter()
                .filter(|l| l.starts_with("#SBATCH"))
                .count()
                == 6
        );
        assert_eq!(
            *lines.last().unwrap(),
            "exec /opt/samosa/bin/samosa eval run --dataset otb --root '/data/my OTB' \
             --shard \"$SLURM_ARRAY_TASK_ID/4\""
        );
        assert!(text.contains("cd /home/u/work\n"));
    }
}
