//! `samosa weights fetch <variant>`: downloads an official SAM 2.1 checkpoint into
//! `weights/`, resuming a partial download (`.part` file) when the server allows it
//! and restarting cleanly when it does not.

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use sam2::{checkpoint_info, parse_variant, CHECKPOINTS};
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
    /// Download an official checkpoint (tiny, small, base_plus, large).
    Fetch {
        variant: String,
        /// Folder to put it in.
        #[arg(long, default_value = "weights")]
        dir: PathBuf,
        /// Download from this address instead of the official one (a mirror).
        #[arg(long)]
        url: Option<String>,
        /// Download again even if the file is already there.
        #[arg(long)]
        force: bool,
    },
    /// List the official checkpoints and where they go.
    List {
        #[arg(long, default_value = "weights")]
        dir: PathBuf,
    },
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        WeightsCommand::List { dir } => {
            for c in CHECKPOINTS {
                let path = dir.join(c.file_name);
                let state = if path.exists() { "present" } else { "missing" };
                println!(
                    "{:<10} {:>6.1}M params  {:<8} {}  <- {}",
                    c.variant.name(),
                    c.published_params_m,
                    state,
                    path.display(),
                    c.url
                );
            }
            Ok(())
        }
        WeightsCommand::Fetch {
            variant,
            dir,
            url,
            force,
        } => {
            let v = parse_variant(&variant).with_context(|| {
                format!("unknown variant {variant:?}: expected tiny, small, base_plus or large")
            })?;
            let info = checkpoint_info(v);
            let url = url.unwrap_or_else(|| info.url.to_string());
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let dest = dir.join(info.file_name);
            if dest.exists() && !force {
                println!(
                    "{} is already there (use --force to download it again)",
                    dest.display()
                );
                return Ok(());
            }
            let bytes = download(&url, &dest, true)?;
            println!("{} ({bytes} bytes)", dest.display());
            Ok(())
        }
    }
}

/// The `.part` file a download of `dest` is written to until it is complete.
pub fn part_path(dest: &Path) -> PathBuf {
    let mut name = dest.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    dest.with_file_name(name)
}

fn unreachable_message(url: &str, dest: &Path, err: &ureq::Transport) -> String {
    format!(
        "cannot reach {url}: {err}.\nThe network is unreachable from this machine (no internet access?). \
         Download the file on a machine that has access and copy it to {}",
        dest.display()
    )
}

/// Downloads `url` to `dest` through `dest.part`, resuming from an existing part.
/// Returns the size of the complete file.
pub fn download(url: &str, dest: &Path, progress: bool) -> Result<u64> {
    let part = part_path(dest);
    for attempt in 0..2 {
        let have = std::fs::metadata(&part).map(|m| m.len()).unwrap_or(0);
        let mut req = ureq::get(url).timeout(std::time::Duration::from_secs(60));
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
            Err(ureq::Error::Transport(t)) => anyhow::bail!(unreachable_message(url, dest, &t)),
        };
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
            .unwrap()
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
                    anyhow::bail!(
                        "downloading {url}: connection lost after {written} bytes ({e}); run the same command again to resume"
                    )
                }
            };
            file.write_all(&buf[..n])
                .with_context(|| format!("writing {}", part.display()))?;
            written += n as u64;
            bar.set_position(written);
        }
        file.flush()?;
        drop(file);
        bar.finish_and_clear();
        if let Some(t) = total {
            anyhow::ensure!(
                written == t,
                "downloading {url}: got {written} of {t} bytes; run the same command again to resume"
            );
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
    }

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
        assert_eq!(download(&url, &dest, false).unwrap(), 200_000);
        assert_eq!(std::fs::read(&dest).unwrap(), body());
        assert!(!part_path(&dest).exists());
    }

    #[test]
    fn resumes_a_partial_download() {
        let (url, _) = serve(Mode::Ranges, 1);
        let dest = tmpdir("resume").join("sam2.1_hiera_tiny.pt");
        std::fs::write(part_path(&dest), &body()[..70_000]).unwrap();
        download(&url, &dest, false).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), body());
    }

    #[test]
    fn restarts_when_the_server_ignores_ranges() {
        let (url, _) = serve(Mode::NoRanges, 1);
        let dest = tmpdir("restart").join("sam2.1_hiera_tiny.pt");
        std::fs::write(part_path(&dest), b"stale bytes from another file").unwrap();
        download(&url, &dest, false).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), body());
    }

    #[test]
    fn a_dropped_connection_keeps_the_part_and_a_rerun_completes() {
        let dest = tmpdir("drop").join("sam2.1_hiera_tiny.pt");
        let (url, _) = serve(Mode::Drop, 1);
        let err = download(&url, &dest, false).unwrap_err().to_string();
        assert!(
            err.contains("run the same command again to resume"),
            "{err}"
        );
        assert!(!dest.exists());
        assert_eq!(std::fs::metadata(part_path(&dest)).unwrap().len(), 100_000);
        let (url, _) = serve(Mode::Ranges, 1);
        download(&url, &dest, false).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), body());
    }

    #[test]
    fn server_errors_and_unreachable_hosts_are_explained() {
        let (url, _) = serve(Mode::NotFound, 1);
        let dest = tmpdir("404").join("x.pt");
        let err = download(&url, &dest, false).unwrap_err().to_string();
        assert!(err.contains("404"), "{err}");
        // a port nobody listens on
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let err = download(&format!("http://127.0.0.1:{port}/x.pt"), &dest, false)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("network is unreachable") && err.contains("x.pt"),
            "{err}"
        );
    }
}
