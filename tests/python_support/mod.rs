//! The external Python clients' gate, shared by the tests that run them.

use std::io::Write;
use std::process::Command;

/// True when `python3 -c "import {imports}"` works. Otherwise the calling test is skipped with a
/// message naming `pip` (the packages to install) and `what` (the check), except under CI
/// (`CI` set), where it panics so that a missing install cannot pass silently.
#[allow(clippy::panic)] // a test helper: the panic is the CI failure
pub fn python_ready(imports: &str, pip: &str, what: &str) -> bool {
    let probe = Command::new("python3")
        .args(["-c", &format!("import {imports}")])
        .output();
    let ok = matches!(&probe, Ok(o) if o.status.success());
    if !ok {
        let why = match probe {
            Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_owned(),
            Err(e) => format!("python3: {e}"),
        };
        if std::env::var_os("CI").is_some() {
            panic!("{what}: Python check required under CI: `pip install {pip}` ({why})");
        }
        // Straight to stderr: libtest captures eprintln!, and a skip should be seen.
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED {what}: `{imports}` not importable ({why}); `pip install {pip}` to run it"
        );
    }
    ok
}
