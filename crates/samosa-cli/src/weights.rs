//! `samosa weights fetch <variant>`: downloads an official checkpoint (SAM 2.1, EdgeTAM) into
//! `weights/`, resuming a partial download (`.part` file) when the server allows it
//! and restarting cleanly when it does not. What arrives is verified before the
//! `.part` is renamed: the byte count the server announced, then a full
//! structural load (every tensor read, CRC and finiteness checked, every tensor
//! name and shape of the variant present). A web page is refused as it arrives.
//! The connection gives up only when no byte came for `--stall-timeout`
//! seconds, never while data is arriving. An existing file is verified too: a
//! damaged one is fetched again instead of being "already there".

use crate::stdout::outln;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use sam2::{checkpoint_info, parse_variant, Variant, CHECKPOINTS};
use std::fs::OpenOptions;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: WeightsCommand,
}

#[derive(clap::Subcommand)]
enum WeightsCommand {
    /// Download an official checkpoint (tiny, small, base_plus, large, edgetam),
    /// trying its sources in turn (the official address, then the Hugging Face copy).
    Fetch {
        variant: String,
        /// Folder to put it in [default: SAMOSA_WEIGHTS_DIR, else the user cache,
        /// $XDG_CACHE_HOME/samosa or ~/.cache/samosa].
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Download from this address only, instead of the official sources (a mirror).
        #[arg(long)]
        url: Option<String>,
        /// Download again even if the file is already there (and verifies).
        #[arg(long)]
        force: bool,
        /// Give up on a source when no data arrived for this many seconds (the
        /// download itself may take as long as it needs).
        #[arg(long, default_value_t = 60, value_name = "SECONDS",
              value_parser = clap::value_parser!(u64).range(1..))]
        stall_timeout: u64,
    },
    /// List the official checkpoints, where each is found (or would be
    /// downloaded to) and where it comes from.
    List {
        /// Look only in this folder.
        #[arg(long)]
        dir: Option<PathBuf>,
    },
}

/// The user cache for weights: `$XDG_CACHE_HOME/samosa`, else `~/.cache/samosa`.
pub fn user_cache_dir() -> Option<PathBuf> {
    let nonempty = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    nonempty("XDG_CACHE_HOME")
        .map(|d| d.join("samosa"))
        .or_else(|| nonempty("HOME").map(|h| h.join(".cache").join("samosa")))
}

/// Where a named checkpoint is downloaded to: `SAMOSA_WEIGHTS_DIR`, else the user cache.
pub fn download_dir() -> Result<PathBuf> {
    if let Some(d) = std::env::var_os("SAMOSA_WEIGHTS_DIR").filter(|v| !v.is_empty()) {
        return Ok(PathBuf::from(d));
    }
    user_cache_dir().context(
        "no folder for downloaded weights: set SAMOSA_WEIGHTS_DIR (neither XDG_CACHE_HOME nor HOME is set)",
    )
}

/// Where a named checkpoint is looked for, in order: `SAMOSA_WEIGHTS_DIR` alone
/// when it is set; else `./weights` (a checkout's folder) and the user cache.
pub fn search_dirs() -> Vec<PathBuf> {
    if let Some(d) = std::env::var_os("SAMOSA_WEIGHTS_DIR").filter(|v| !v.is_empty()) {
        return vec![PathBuf::from(d)];
    }
    std::iter::once(PathBuf::from("weights"))
        .chain(user_cache_dir())
        .collect()
}

/// The addresses a checkpoint is downloaded from, in order: `SAMOSA_WEIGHTS_URL`
/// (a mirror folder) alone when it is set, else the official sources.
pub fn sources(info: &sam2::CheckpointInfo) -> Vec<String> {
    match std::env::var("SAMOSA_WEIGHTS_URL") {
        Ok(base) if !base.is_empty() => {
            vec![format!("{}/{}", base.trim_end_matches('/'), info.file_name)]
        }
        _ => info.sources().iter().map(|s| s.to_string()).collect(),
    }
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        WeightsCommand::List { dir } => {
            let dirs = match dir {
                Some(d) => vec![d],
                None => search_dirs(),
            };
            let download_to = match dirs.as_slice() {
                [only] => only.clone(),
                _ => download_dir()?,
            };
            let mut out = std::io::stdout().lock();
            for c in CHECKPOINTS {
                let found = dirs
                    .iter()
                    .map(|d| d.join(c.file_name))
                    .find(|p| p.is_file());
                let (state, path) = match found {
                    Some(p) => ("present", p),
                    None => ("missing", download_to.join(c.file_name)),
                };
                writeln!(
                    out,
                    "{:<10} {:>6.1}M params  {:<8} {}  <- {}",
                    c.variant.name(),
                    c.published_params_m,
                    state,
                    path.display(),
                    sources(&c).join(" | ")
                )
                .context("writing to stdout")?;
            }
            Ok(())
        }
        WeightsCommand::Fetch {
            variant,
            dir,
            url,
            force,
            stall_timeout,
        } => {
            let v = parse_variant(&variant).with_context(|| {
                format!("unknown variant {variant:?}: expected tiny, small, base_plus, large or edgetam")
            })?;
            let info = checkpoint_info(v);
            let urls = match url {
                Some(u) => vec![u],
                None => sources(info),
            };
            let dir = match dir {
                Some(d) => d,
                None => download_dir()?,
            };
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let dest = dir.join(info.file_name);
            if dest.exists() && !force {
                match verify_checkpoint(&dest, v) {
                    Ok(()) => {
                        outln!(
                            "{} is already there and verified (use --force to download it again)",
                            dest.display()
                        );
                        return Ok(());
                    }
                    Err(e) => eprintln!(
                        "{} is damaged ({}); downloading it again",
                        dest.display(),
                        crate::error_text(&e)
                    ),
                }
            }
            let stall = std::time::Duration::from_secs(stall_timeout);
            let bytes = download_from_any(&urls, &dest, true, stall, &|p: &Path| {
                verify_checkpoint(p, v)
            })?;
            outln!("{} ({bytes} bytes, verified)", dest.display());
            Ok(())
        }
    }
}

/// [`download`] from each of `urls` in turn until one gives a verified file;
/// when none does, the error says what each source answered and every other
/// way to get the file.
pub fn download_from_any(
    urls: &[String],
    dest: &Path,
    progress: bool,
    stall: std::time::Duration,
    verify: &dyn Fn(&Path) -> Result<()>,
) -> Result<u64> {
    let mut failures = Vec::new();
    for (k, url) in urls.iter().enumerate() {
        match download(url, dest, progress, stall, verify) {
            Ok(n) => return Ok(n),
            Err(e) => {
                let why = crate::error_text(&e);
                if k + 1 < urls.len() {
                    eprintln!("{why}\ntrying the next source");
                }
                failures.push(why);
            }
        }
    }
    let tried: Vec<String> = failures.iter().map(|f| format!("  - {f}")).collect();
    anyhow::bail!(
        "could not download {}:\n{}\nOther ways to get it: copy the file (downloaded on a machine with \
         internet access) to {}; or name a mirror folder with --url (weights fetch) or \
         SAMOSA_WEIGHTS_URL; or point SAMOSA_WEIGHTS_DIR at a folder that has it; or pass the \
         file itself with --checkpoint PATH",
        dest.file_name().unwrap_or_default().to_string_lossy(),
        tried.join("\n"),
        dest.display()
    )
}

/// What `--checkpoint` names: a file (used as it is), or a model name
/// (`tiny`, `small`, `base_plus`, `large`, `edgetam`) where no such file exists, meaning
/// `sam2.1_hiera_<variant>.pt` (`edgetam.pt`) from [`search_dirs`] (`./weights`, then
/// the user cache; `SAMOSA_WEIGHTS_DIR` alone when set), downloaded into
/// [`download_dir`] and verified on first use from [`sources`]. Returns the file
/// and the variant the name implies (checked against `--variant`).
pub fn resolve_checkpoint(
    arg: &Path,
    requested: Option<Variant>,
) -> Result<(PathBuf, Option<Variant>)> {
    let by_name = arg
        .to_str()
        .filter(|s| !arg.exists() && !s.contains(['/', '\\', '.']))
        .and_then(parse_variant);
    let Some(v) = by_name else {
        return Ok((arg.to_path_buf(), requested));
    };
    if let Some(r) = requested.filter(|r| *r != v) {
        anyhow::bail!(
            "--checkpoint {} names the {} variant but --variant asks for {}",
            arg.display(),
            v.name(),
            r.name()
        );
    }
    let info = checkpoint_info(v);
    if let Some(found) = search_dirs()
        .into_iter()
        .map(|d| d.join(info.file_name))
        .find(|p| p.is_file())
    {
        // the loader checks it as thoroughly as `weights fetch` would
        return Ok((found, Some(v)));
    }
    let dir = download_dir()?;
    let dest = dir.join(info.file_name);
    let urls = sources(info);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    eprintln!(
        "--checkpoint {}: {} is not there yet; downloading it from {} (first use)",
        arg.display(),
        dest.display(),
        urls[0]
    );
    download_from_any(
        &urls,
        &dest,
        true,
        std::time::Duration::from_secs(60),
        &|p: &Path| verify_checkpoint(p, v),
    )?;
    eprintln!("{} downloaded and verified", dest.display());
    Ok((dest, Some(v)))
}

/// A full structural load of `path` as the official `variant`: every tensor
/// read (CRC, declared sizes and finite values checked by the loader), the
/// variant detected from the shapes, and every tensor name and shape the video
/// model needs present with nothing else.
pub fn verify_checkpoint(path: &Path, variant: Variant) -> Result<()> {
    let ckpt = sam2::Checkpoint::load(path)?;
    let found = ckpt.resolve_variant(Some(variant))?;
    let config = sam2::Sam2Config::official(found);
    ckpt.check_keys(
        &config.label(),
        &sam2::Sam2VideoModel::expected_tensors(&config)?,
        sam2::is_batch_norm_counter,
    )?;
    Ok(())
}

/// The `.part` file a download of `dest` is written to until it is complete.
pub fn part_path(dest: &Path) -> PathBuf {
    let mut name = dest.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    dest.with_file_name(name)
}

/// What a transport failure means, in words: which of DNS, connection,
/// redirects, address or TLS failed (ureq's kinds), and the underlying cause.
fn transport_message(url: &str, err: &ureq::Transport) -> String {
    use ureq::ErrorKind as K;
    let what = match err.kind() {
        K::InvalidUrl => "it is not a valid URL".to_string(),
        K::UnknownScheme => "only http:// and https:// addresses can be downloaded (for a local \
             file, copy it into the weights folder or pass --checkpoint PATH)"
            .to_string(),
        K::Dns => {
            "the host name does not resolve (no internet access, or a mistyped host?)".to_string()
        }
        K::ConnectionFailed => {
            "the connection failed (refused, or the host is unreachable from this machine)"
                .to_string()
        }
        K::TooManyRedirects => "the server redirected too many times (a redirect loop)".to_string(),
        K::BadStatus | K::BadHeader => "the server's answer is not valid HTTP".to_string(),
        K::Io => "the connection broke or timed out before the server answered".to_string(),
        K::InsecureRequestHttpsOnly => "an https address redirected to plain http".to_string(),
        other => format!("{other}"),
    };
    let cause = err
        .message()
        .map(str::to_string)
        .or_else(|| std::error::Error::source(err).map(|e| e.to_string()));
    match cause {
        Some(c) => format!("downloading {url}: {what} ({c})"),
        None => format!("downloading {url}: {what}"),
    }
}

/// The start of a body that is a web page (an error or login page served in
/// place of the file), if it is one.
fn web_page(head: &[u8]) -> Option<String> {
    let text = String::from_utf8_lossy(&head[..head.len().min(512)]).to_string();
    let t = text.trim_start().to_ascii_lowercase();
    (t.starts_with("<!doctype html") || t.starts_with("<html") || t.starts_with("<?xml")).then(
        || {
            text.split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
                .chars()
                .take(120)
                .collect()
        },
    )
}

/// Downloads `url` to `dest` through `dest.part`, resuming from an existing part.
/// Gives up when no byte arrives for `stall` (however long the whole takes);
/// `verify` is run on the complete `.part` before it is renamed to `dest`, and a
/// part that fails it is removed. Returns the size of the complete file.
pub fn download(
    url: &str,
    dest: &Path,
    progress: bool,
    stall: std::time::Duration,
    verify: &dyn Fn(&Path) -> Result<()>,
) -> Result<u64> {
    let lower = url.to_ascii_lowercase();
    if !lower.starts_with("http://") && !lower.starts_with("https://") {
        let how = if lower.starts_with("file:") || url.starts_with('/') {
            "for a file on this machine, copy it into the weights folder or pass it with \
             --checkpoint PATH"
        } else {
            "give the whole address, e.g. https://host/folder/"
        };
        anyhow::bail!(
            "downloading {url}: only http:// and https:// addresses can be downloaded; {how}"
        );
    }
    let part = part_path(dest);
    let agent = ureq::AgentBuilder::new()
        .timeout_connect(stall.min(std::time::Duration::from_secs(30)))
        .timeout_read(stall)
        .timeout_write(stall)
        .build();
    for attempt in 0..2 {
        let have = std::fs::metadata(&part).map(|m| m.len()).unwrap_or(0);
        let mut req = agent.get(url);
        if have > 0 {
            req = req.set("Range", &format!("bytes={have}-"));
        }
        let resp = match req.call() {
            Ok(r) => r,
            Err(ureq::Error::Status(416, _)) if attempt == 0 => {
                // the part does not fit what the server has now: start over
                std::fs::remove_file(&part).ok();
                continue;
            }
            Err(ureq::Error::Status(code, r)) => {
                anyhow::bail!(
                    "downloading {url}: the server answered {code} {}",
                    r.status_text()
                )
            }
            Err(ureq::Error::Transport(t)) => anyhow::bail!(transport_message(url, &t)),
        };
        if resp.content_type().eq_ignore_ascii_case("text/html") {
            let mut head = Vec::new();
            resp.into_reader().take(512).read_to_end(&mut head).ok();
            anyhow::bail!(
                "downloading {url}: the server sent a web page (text/html), not a checkpoint{}; nothing was saved",
                web_page(&head).map(|t| format!(": {t:?}")).unwrap_or_default()
            );
        }
        let resuming = resp.status() == 206;
        let remaining: Option<u64> = resp.header("Content-Length").and_then(|v| v.parse().ok());
        let start = if resuming { have } else { 0 };
        let total = remaining.map(|r| r + start);
        let mut file = OpenOptions::new()
            .create(true)
            .write(true)
            .append(resuming)
            .truncate(!resuming)
            .open(&part)
            .with_context(|| format!("opening {}", part.display()))?;
        let bar = if progress {
            ProgressBar::new(total.unwrap_or(0))
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{msg} [{bar:40}] {bytes}/{total_bytes} {bytes_per_sec} ETA {eta}",
            )
            .expect("static template")
            .progress_chars("=> "),
        );
        bar.set_message(
            dest.file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned(),
        );
        bar.set_position(start);
        let mut reader = resp.into_reader();
        let mut buf = vec![0u8; 1 << 16];
        let mut written = start;
        loop {
            let n = match reader.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) => {
                    bar.abandon();
                    let why = if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                    ) {
                        format!(
                            "no data for {} s (the connection stalled)",
                            stall.as_secs_f64()
                        )
                    } else {
                        format!("connection lost ({e})")
                    };
                    anyhow::bail!(
                        "downloading {url}: {why} after {written} bytes; run the same command again to resume"
                    )
                }
            };
            if written == 0 {
                if let Some(t) = web_page(&buf[..n]) {
                    drop(file);
                    std::fs::remove_file(&part).ok();
                    anyhow::bail!(
                        "downloading {url}: the server sent a web page, not a checkpoint: {t:?}; nothing was saved"
                    );
                }
            }
            file.write_all(&buf[..n])
                .with_context(|| format!("writing {}", part.display()))?;
            written += n as u64;
            bar.set_position(written);
        }
        file.flush()
            .and_then(|_| file.sync_all())
            .with_context(|| format!("writing {}", part.display()))?;
        drop(file);
        bar.finish_and_clear();
        if let Some(t) = total {
            anyhow::ensure!(
                written == t,
                "downloading {url}: got {written} of {t} bytes; run the same command again to resume"
            );
        }
        if let Err(e) = verify(&part) {
            std::fs::remove_file(&part).ok();
            return Err(e.context(format!(
                "downloading {url}: the {written} bytes received are not a valid checkpoint (removed; {} was not written)",
                dest.display()
            )));
        }
        std::fs::rename(&part, dest)
            .with_context(|| format!("moving {} to {}", part.display(), dest.display()))?;
        return Ok(written);
    }
    anyhow::bail!("downloading {url}: the server refused to resume or restart the download")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufRead, BufReader};
    use std::net::TcpListener;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;

    #[derive(Clone, Copy, PartialEq)]
    enum Mode {
        Ranges,
        NoRanges,
        NotFound,
        /// sends only the first half of the body, then closes
        Drop,
        /// an HTML error page with status 200
        Html,
        /// the same page as application/octet-stream
        HtmlAsBytes,
        /// the body in 8 pieces 250 ms apart (2 s in all, never 1 s without data)
        Slow,
        /// half the body, then nothing for 3 s
        Stall,
        /// 302 to the same address, forever
        RedirectLoop,
    }

    const STALL: std::time::Duration = std::time::Duration::from_secs(5);

    fn accept(_: &Path) -> Result<()> {
        Ok(())
    }

    const PAGE: &[u8] = b"<!DOCTYPE html><html><head><title>403 Forbidden</title></head><body>Access denied</body></html>";

    fn body() -> Vec<u8> {
        (0..200_000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect()
    }

    /// A small HTTP/1.1 server on 127.0.0.1 serving `body()` at any path; counts requests.
    fn serve(mode: Mode, requests: usize) -> (String, Arc<AtomicUsize>) {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let count = Arc::new(AtomicUsize::new(0));
        let c = count.clone();
        std::thread::spawn(move || {
            for stream in listener.incoming().take(requests) {
                let mut stream = stream.unwrap();
                c.fetch_add(1, Ordering::SeqCst);
                let mut reader = BufReader::new(stream.try_clone().unwrap());
                let mut range_start = None;
                loop {
                    let mut line = String::new();
                    if reader.read_line(&mut line).unwrap() == 0 || line == "\r\n" {
                        break;
                    }
                    if let Some(v) = line.to_ascii_lowercase().strip_prefix("range: bytes=") {
                        range_start = v.trim().trim_end_matches('-').parse::<usize>().ok();
                    }
                }
                let data = body();
                let reply = match (mode, range_start) {
                    (Mode::RedirectLoop, _) => {
                        format!("HTTP/1.1 302 Found\r\nLocation: http://{addr}/x.pt\r\nContent-Length: 0\r\nConnection: close\r\n\r\n").into_bytes()
                    }
                    (Mode::NotFound, _) => {
                        b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
                            .to_vec()
                    }
                    (Mode::Ranges, Some(s)) => {
                        let mut r = format!(
                            "HTTP/1.1 206 Partial Content\r\nContent-Length: {}\r\nContent-Range: bytes {s}-{}/{}\r\nConnection: close\r\n\r\n",
                            data.len() - s,
                            data.len() - 1,
                            data.len()
                        )
                        .into_bytes();
                        r.extend_from_slice(&data[s..]);
                        r
                    }
                    (Mode::Html | Mode::HtmlAsBytes, _) => {
                        let kind = if mode == Mode::Html {
                            "text/html"
                        } else {
                            "application/octet-stream"
                        };
                        let mut r = format!(
                            "HTTP/1.1 200 OK\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                            PAGE.len()
                        )
                        .into_bytes();
                        r.extend_from_slice(PAGE);
                        r
                    }
                    (Mode::Slow | Mode::Stall, _) => {
                        let head = format!(
                            "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                            data.len()
                        );
                        let _ = stream.write_all(head.as_bytes());
                        if mode == Mode::Slow {
                            for piece in data.chunks(data.len() / 8) {
                                let _ = stream.write_all(piece);
                                let _ = stream.flush();
                                std::thread::sleep(std::time::Duration::from_millis(250));
                            }
                        } else {
                            let _ = stream.write_all(&data[..data.len() / 2]);
                            let _ = stream.flush();
                            std::thread::sleep(std::time::Duration::from_secs(3));
                        }
                        continue;
                    }
                    (Mode::Drop, _) => {
                        let mut r = format!(
                            "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                            data.len()
                        )
                        .into_bytes();
                        r.extend_from_slice(&data[..data.len() / 2]);
                        r
                    }
                    _ => {
                        let mut r = format!(
                            "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                            data.len()
                        )
                        .into_bytes();
                        r.extend_from_slice(&data);
                        r
                    }
                };
                let _ = stream.write_all(&reply);
            }
        });
        (format!("http://{addr}/sam2.1_hiera_tiny.pt"), count)
    }

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("samosa-weights-{}-{name}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn downloads_a_whole_file() {
        let (url, _) = serve(Mode::Ranges, 1);
        let dest = tmpdir("whole").join("sam2.1_hiera_tiny.pt");
        assert_eq!(
            download(&url, &dest, false, STALL, &accept).unwrap(),
            200_000
        );
        assert_eq!(std::fs::read(&dest).unwrap(), body());
        assert!(!part_path(&dest).exists());
    }

    #[test]
    fn resumes_a_partial_download() {
        let (url, _) = serve(Mode::Ranges, 1);
        let dest = tmpdir("resume").join("sam2.1_hiera_tiny.pt");
        std::fs::write(part_path(&dest), &body()[..70_000]).unwrap();
        download(&url, &dest, false, STALL, &accept).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), body());
    }

    #[test]
    fn restarts_when_the_server_ignores_ranges() {
        let (url, _) = serve(Mode::NoRanges, 1);
        let dest = tmpdir("restart").join("sam2.1_hiera_tiny.pt");
        std::fs::write(part_path(&dest), b"stale bytes from another file").unwrap();
        download(&url, &dest, false, STALL, &accept).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), body());
    }

    #[test]
    fn a_dropped_connection_keeps_the_part_and_a_rerun_completes() {
        let dest = tmpdir("drop").join("sam2.1_hiera_tiny.pt");
        let (url, _) = serve(Mode::Drop, 1);
        let err = download(&url, &dest, false, STALL, &accept)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("run the same command again to resume"),
            "{err}"
        );
        assert!(!dest.exists());
        assert_eq!(std::fs::metadata(part_path(&dest)).unwrap().len(), 100_000);
        let (url, _) = serve(Mode::Ranges, 1);
        download(&url, &dest, false, STALL, &accept).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), body());
    }

    #[test]
    fn server_errors_and_unreachable_hosts_are_explained() {
        let (url, _) = serve(Mode::NotFound, 1);
        let dest = tmpdir("404").join("x.pt");
        let err = download(&url, &dest, false, STALL, &accept)
            .unwrap_err()
            .to_string();
        assert!(err.contains("404"), "{err}");
        // a port nobody listens on
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let err = download(
            &format!("http://127.0.0.1:{port}/x.pt"),
            &dest,
            false,
            STALL,
            &accept,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("the connection failed") && err.contains("x.pt"),
            "{err}"
        );
        // what each transport failure is, named
        let err = download("file:///tmp/x.pt", &dest, false, STALL, &accept)
            .unwrap_err()
            .to_string();
        assert!(err.contains("only http:// and https://"), "{err}");
        let err = download("http://exa mple/x.pt", &dest, false, STALL, &accept)
            .unwrap_err()
            .to_string();
        assert!(err.contains("not a valid URL"), "{err}");
        let (url, _) = serve(Mode::RedirectLoop, 20);
        let err = download(&url, &dest, false, STALL, &accept)
            .unwrap_err()
            .to_string();
        assert!(err.contains("redirect loop"), "{err}");
    }

    #[test]
    fn each_source_is_tried_and_all_their_failures_are_told() {
        let dir = tmpdir("sources");
        let dest = dir.join("sam2.1_hiera_tiny.pt");
        let (missing, _) = serve(Mode::NotFound, 1);
        let (page, _) = serve(Mode::Html, 1);
        let (good, _) = serve(Mode::Ranges, 1);
        let n = download_from_any(
            &[missing.clone(), page.clone(), good],
            &dest,
            false,
            STALL,
            &accept,
        )
        .unwrap();
        assert_eq!(n, body().len() as u64);
        assert_eq!(std::fs::read(&dest).unwrap(), body());
        std::fs::remove_file(&dest).unwrap();
        let (missing, _) = serve(Mode::NotFound, 1);
        let (page, _) = serve(Mode::Html, 1);
        let err = download_from_any(
            &[missing.clone(), page.clone()],
            &dest,
            false,
            STALL,
            &accept,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains(&format!("{missing}: the server answered 404"))
                && err.contains(&format!("downloading {page}: the server sent a web page"))
                && err.contains(&dest.display().to_string())
                && err.contains("SAMOSA_WEIGHTS_URL")
                && err.contains("--checkpoint PATH"),
            "{err}"
        );
        assert!(!dest.exists());
    }

    #[test]
    fn a_slow_download_finishes_and_a_stalled_one_says_so() {
        let second = std::time::Duration::from_secs(1);
        let (url, _) = serve(Mode::Slow, 1);
        let dest = tmpdir("slow").join("sam2.1_hiera_tiny.pt");
        // 2 s in all with a 1 s stall limit: no total timeout
        assert_eq!(
            download(&url, &dest, false, second, &accept).unwrap(),
            200_000
        );
        assert_eq!(std::fs::read(&dest).unwrap(), body());

        let (url, _) = serve(Mode::Stall, 1);
        let dest = tmpdir("stall").join("sam2.1_hiera_tiny.pt");
        let t = std::time::Instant::now();
        let err = download(&url, &dest, false, second, &accept)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no data for 1 s (the connection stalled) after 100000 bytes")
                && err.contains("run the same command again to resume"),
            "{err}"
        );
        assert!(t.elapsed() < std::time::Duration::from_millis(2900));
        assert_eq!(std::fs::metadata(part_path(&dest)).unwrap().len(), 100_000);
    }

    #[test]
    fn a_web_page_is_refused_and_nothing_saved() {
        for mode in [Mode::Html, Mode::HtmlAsBytes] {
            let (url, _) = serve(mode, 1);
            let dest = tmpdir("html").join("sam2.1_hiera_small.pt");
            let err = download(&url, &dest, false, STALL, &accept)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("web page")
                    && err.contains("403 Forbidden")
                    && err.contains("nothing was saved"),
                "{err}"
            );
            assert!(!dest.exists() && !part_path(&dest).exists());
        }
    }

    #[test]
    fn what_fails_verification_is_removed_and_never_renamed() {
        let (url, _) = serve(Mode::Ranges, 1);
        let dest = tmpdir("verify").join("sam2.1_hiera_tiny.pt");
        let err = download(&url, &dest, false, STALL, &|p: &Path| {
            verify_checkpoint(p, Variant::Tiny)
        })
        .unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("200000 bytes received are not a valid checkpoint")
                && msg.contains("sam2.1_hiera_tiny.pt.part")
                && msg.contains("not a checkpoint"),
            "{msg}"
        );
        assert!(!dest.exists() && !part_path(&dest).exists());
    }

    #[test]
    fn a_damaged_existing_file_is_fetched_again() {
        let dir = tmpdir("damaged");
        let dest = dir.join("sam2.1_hiera_tiny.pt");
        std::fs::write(&dest, PAGE).unwrap();
        let e = verify_checkpoint(&dest, Variant::Tiny)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sam2.1_hiera_tiny.pt") && e.contains("not a checkpoint"),
            "{e}"
        );
        let (url, count) = serve(Mode::Ranges, 1);
        let args = Args {
            command: WeightsCommand::Fetch {
                variant: "tiny".into(),
                dir: Some(dir.clone()),
                url: Some(url),
                force: false,
                stall_timeout: 5,
            },
        };
        // the server's bytes are no checkpoint either: refused, but it was asked
        let err = format!("{:#}", run(args).unwrap_err());
        assert!(err.contains("not a valid checkpoint"), "{err}");
        assert_eq!(
            count.load(Ordering::SeqCst),
            1,
            "not skipped as already there"
        );
    }

    /// A 200 server for one request, sending `data`.
    fn serve_bytes(data: Vec<u8>) -> String {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        std::thread::spawn(move || {
            if let Some(Ok(mut stream)) = listener.incoming().next() {
                let mut reader = BufReader::new(stream.try_clone().unwrap());
                let mut line = String::new();
                while reader.read_line(&mut line).unwrap_or(0) > 0 && line != "\r\n" {
                    line.clear();
                }
                let head = format!(
                    "HTTP/1.1 200 OK\r\nContent-Type: application/octet-stream\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                    data.len()
                );
                let _ = stream.write_all(head.as_bytes());
                let _ = stream.write_all(&data);
            }
        });
        format!("http://{addr}/sam2.1_hiera_tiny.pt")
    }

    /// A file with every tensor of the tiny variant (zeros, 156 MB) downloads,
    /// verifies and is renamed; the same file is refused as another variant.
    #[test]
    fn a_complete_checkpoint_verifies() {
        let config = sam2::Sam2Config::official(Variant::Tiny);
        let tensors: std::collections::HashMap<String, candle_core::Tensor> =
            sam2::Sam2VideoModel::expected_tensors(&config)
                .unwrap()
                .into_iter()
                .map(|(k, shape)| {
                    let t = candle_core::Tensor::zeros(
                        shape,
                        candle_core::DType::F32,
                        &candle_core::Device::Cpu,
                    )
                    .unwrap();
                    (k, t)
                })
                .collect();
        let dir = tmpdir("complete");
        let made = dir.join("made.safetensors");
        candle_core::safetensors::save(&tensors, &made).unwrap();
        drop(tensors);
        let bytes = std::fs::read(&made).unwrap();
        std::fs::remove_file(&made).unwrap();
        let len = bytes.len() as u64;
        let url = serve_bytes(bytes);
        let dest = dir.join("sam2.1_hiera_tiny.pt");
        let got = download(&url, &dest, false, STALL, &|p: &Path| {
            verify_checkpoint(p, Variant::Tiny)
        })
        .unwrap();
        assert_eq!(got, len);
        assert!(dest.is_file() && !part_path(&dest).exists());
        let e = verify_checkpoint(&dest, Variant::Small)
            .unwrap_err()
            .to_string();
        assert!(e.contains("tiny") && e.contains("small"), "{e}");
        std::fs::remove_dir_all(dir).ok();
    }
}
