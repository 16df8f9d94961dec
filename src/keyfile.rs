//! Signing key files: 64 hex digits or 32 raw bytes, readable by their owner alone.
//!
//! A key file with group access is loaded with a warning; one that anyone may read is
//! refused, as ssh refuses a private key others can read. Nothing here ever prints the
//! key. The bridge's signing timestamps live beside it in `KEY.state`.

use std::path::{Path, PathBuf};

use skein_protocol::signing::SecretKey;

/// A loaded key and, if its mode is looser than 0600 but not world-readable, a warning.
#[derive(Debug)]
pub struct LoadedKey {
    pub key: SecretKey,
    pub warning: Option<String>,
}

/// Loads the key at `path`, refusing it (with the reason) if it cannot be read, is
/// world-readable, or is not a key.
pub fn load(path: &Path) -> Result<LoadedKey, String> {
    let meta = std::fs::metadata(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let warning = mode_warning(path, &meta)?;
    let bytes = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let key = SecretKey::parse(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(LoadedKey { key, warning })
}

#[cfg(unix)]
fn mode_warning(path: &Path, meta: &std::fs::Metadata) -> Result<Option<String>, String> {
    use std::os::unix::fs::PermissionsExt;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o007 != 0 {
        return Err(format!(
            "{}: mode {mode:04o} lets anyone on this machine use the key; `chmod 600` it",
            path.display()
        ));
    }
    Ok((mode & 0o070 != 0).then(|| {
        format!(
            "{}: mode {mode:04o} lets its group read the key; 0600 is safer",
            path.display()
        )
    }))
}

#[cfg(not(unix))]
fn mode_warning(_: &Path, _: &std::fs::Metadata) -> Result<Option<String>, String> {
    Ok(None)
}

/// Writes a new random key to `path` with mode 0600, refusing to overwrite a file.
pub fn create(path: &Path) -> Result<(), String> {
    use std::io::Write;
    let mut bytes = [0u8; 32];
    getrandom_fill(&mut bytes).map_err(|e| format!("no randomness: {e}"))?;
    let key = SecretKey::from_bytes(bytes);
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let mut f = options
        .open(path)
        .map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
    writeln!(f, "{}", key.to_hex()).map_err(|e| format!("{}: {e}", path.display()))
}

/// Fills `out` from the operating system's generator.
pub fn getrandom_fill(out: &mut [u8]) -> std::io::Result<()> {
    use std::io::Read;
    std::fs::File::open("/dev/urandom")?.read_exact(out)
}

/// The host's signing time now: 10 µs since 2015 (MAVLink's signing timestamp).
pub fn signing_time_now() -> u64 {
    let unix_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    skein_protocol::signing::timestamp_from_unix_us(unix_us)
}

/// Where the bridge keeps its signing timestamps for the key at `key_path`.
pub fn state_path(key_path: &Path) -> PathBuf {
    let mut p = key_path.as_os_str().to_owned();
    p.push(".state");
    PathBuf::from(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_mode(dir: &Path, name: &str, mode: u32, contents: &[u8]) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let p = dir.join(name);
        std::fs::write(&p, contents).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p
    }

    #[test]
    fn modes_are_checked_and_the_key_never_appears_in_a_message() {
        let dir = tempfile::tempdir().unwrap();
        let hex = "ab".repeat(32);
        let ok = with_mode(dir.path(), "ok.key", 0o600, hex.as_bytes());
        let loaded = load(&ok).unwrap();
        assert!(loaded.warning.is_none());
        assert_eq!(loaded.key.to_hex(), hex);
        let group = with_mode(dir.path(), "group.key", 0o640, hex.as_bytes());
        let w = load(&group).unwrap().warning.unwrap();
        assert!(w.contains("0640") && !w.contains(&hex), "{w}");
        let world = with_mode(dir.path(), "world.key", 0o644, hex.as_bytes());
        let e = load(&world).unwrap_err();
        assert!(e.contains("chmod 600") && !e.contains(&hex), "{e}");
        let short = with_mode(dir.path(), "short.key", 0o600, b"abcd");
        assert!(load(&short).unwrap_err().contains("4 bytes"));
    }

    #[test]
    fn a_new_key_is_private_and_loads_back() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("new.key");
        create(&p).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o600);
        let a = load(&p).unwrap().key;
        assert!(create(&p).is_err(), "never overwrites");
        let q = dir.path().join("other.key");
        create(&q).unwrap();
        assert_ne!(load(&q).unwrap().key, a);
        assert_eq!(state_path(&p), dir.path().join("new.key.state"));
    }
}
