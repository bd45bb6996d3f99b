//! The run folder of a resumable training command (`train-prior`, `train-refiner`): its `config.toml`, written
//! when the run starts, refused when the folder is already used, and compared with the configuration a resume
//! brings, so a run is only ever continued with the settings it began with.

use std::path::Path;

use anyhow::Context;

use crate::error::input_error;

/// The configuration stored in `<run_dir>/config.toml`.
pub fn read_run_config<C: serde::de::DeserializeOwned>(run_dir: &Path) -> anyhow::Result<C> {
    let path = run_dir.join("config.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| input_error(&path, format!("cannot read: {e}")))?;
    toml::from_str(&text).map_err(|e| input_error(&path, crate::error::toml_error_line(&text, &e)))
}

/// Creates a fresh run folder holding `cfg` (refusing a used one), or checks that a resumed one holds `cfg` and
/// removes the temporaries a killed process left.
pub fn prepare_run_dir<C>(cfg: &C, dir: &Path, resume: bool) -> anyhow::Result<()>
where
    C: serde::Serialize + serde::de::DeserializeOwned + PartialEq,
{
    if resume {
        let stored: C = read_run_config(dir)?;
        if stored != *cfg {
            return Err(input_error(dir.join("config.toml"), "differs from the configuration being resumed"));
        }
        crate::files::remove_stale_temporaries(dir);
        return Ok(());
    }
    if dir.exists() && std::fs::read_dir(dir).map(|mut d| d.next().is_some()).unwrap_or(true) {
        return Err(input_error(dir, "run folder exists; resume it with --resume or choose another name"));
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    crate::files::write_atomically(&dir.join("config.toml"), toml::to_string(cfg)?.as_bytes())
}
