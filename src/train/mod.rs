//! Offline training (the `robocap-train` binary's library side).

pub mod bc;
pub mod classify;
pub mod epochs;
pub mod limits;
pub mod owe;
pub(crate) mod parallel;
pub mod pwp;

/// Reads a trainer's hyperparameters from a TOML file; errors (unknown keys included, where
/// the config denies them) name the file.
pub fn read_toml_config<T: serde::de::DeserializeOwned>(
    path: &std::path::Path,
) -> anyhow::Result<T> {
    let text =
        std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}
