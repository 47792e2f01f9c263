//! What the command-line tests share.

use std::process::Command;

/// Runs the `samosa` binary: (success, stdout, stderr).
pub fn samosa(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_samosa"))
        .args(args)
        .output()
        .expect("run samosa");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}
