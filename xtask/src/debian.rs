//! Installing a Debian package that an xtask needs (MPPICFoam for
//! `bench --vs-openfoam`, valgrind for `bench --instructions`).

use std::process::Command;

/// Make sure `package` provides what `have` checks, installing it with
/// `apt-get` when it is missing and this runs as root; otherwise an error
/// message that says how to install it. `what` names it in messages.
pub fn ensure_package(package: &str, what: &str, have: impl Fn() -> bool) -> Result<(), String> {
    if have() {
        return Ok(());
    }
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    if !root {
        return Err(format!(
            "{what} is not installed: run `apt-get install {package}` as root"
        ));
    }
    eprintln!("installing the Debian package {package} ({what}) …");
    let status = Command::new("apt-get")
        .args(["install", "-y", "-qq", package])
        .env("DEBIAN_FRONTEND", "noninteractive")
        .status()
        .map_err(|e| format!("apt-get: {e}"))?;
    if status.success() && have() {
        Ok(())
    } else {
        Err(format!(
            "`apt-get install {package}` did not provide {what}"
        ))
    }
}
