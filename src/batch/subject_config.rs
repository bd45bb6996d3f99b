//! A subject's fit config: the manifest's base config (or the embedded demo), the subject's `overrides` merged in
//! table by table, its name and population seed set, and the result validated as a whole (unknown keys, values,
//! stage names, the prior and refiner files its stages read), so a typo in an override is refused before anything
//! is submitted.

use std::path::Path;

use crate::avatar::config::{FitConfig, DEMO_TOML};

/// The complete config of subject `name`: `config` (relative to `dir`; `None`: the embedded demo) with `overrides`
/// merged in, `name` and `capture.population_seed` set. The error is one line without the subject's name.
pub fn resolve(
    name: &str,
    config: Option<&Path>,
    overrides: &toml::Table,
    population_seed: Option<u64>,
    dir: &Path,
) -> Result<FitConfig, String> {
    let (text, origin) = match config {
        None => (DEMO_TOML.to_string(), "the embedded demo config".to_string()),
        Some(p) => {
            let path = dir.join(p);
            let text =
                std::fs::read_to_string(&path).map_err(|e| format!("cannot read config {}: {e}", path.display()))?;
            (text, format!("config {}", path.display()))
        }
    };
    FitConfig::from_toml(&text).map_err(|e| format!("{origin}: {e}"))?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| format!("{origin}: {e}"))?;
    merge(&mut table, overrides);
    table.insert("name".into(), toml::Value::String(name.to_string()));
    if let Some(seed) = population_seed {
        let seed = i64::try_from(seed).map_err(|_| "population_seed is too large".to_string())?;
        let capture = table.entry("capture").or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(c) = capture {
            c.insert("population_seed".into(), toml::Value::Integer(seed));
        }
    }
    let merged = toml::to_string(&table).map_err(|e| format!("overrides: {e}"))?;
    let config =
        FitConfig::from_toml(&merged).map_err(|e| format!("overrides: {}", without_position(&e.to_string())))?;
    crate::pipeline::stage::validate_stages(&config).map_err(|e| format!("{origin}: {e}"))?;
    config.avatarback.check_inputs(&config.stages).map_err(|e| crate::error::one_line(&format!("{e:#}")))?;
    Ok(config)
}

/// Merges `over` into `base`: tables key by key (recursively), any other value replaced.
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (key, value) in over {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// A config error without the `line L, column C: ` of a text the user never saw (the merged config).
fn without_position(msg: &str) -> &str {
    match msg.split_once(": ") {
        Some((pos, rest)) if pos.starts_with("line ") && pos.contains(", column ") => rest,
        _ => msg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_merge_table_by_table() {
        let mut base: toml::Table = toml::from_str("a = 1\n[t]\nx = 1\ny = 2\n").unwrap();
        let over: toml::Table = toml::from_str("b = 3\nt = { y = 5, z = 6 }\n").unwrap();
        merge(&mut base, &over);
        let want: toml::Table = toml::from_str("a = 1\nb = 3\n[t]\nx = 1\ny = 5\nz = 6\n").unwrap();
        assert_eq!(base, want);
    }

    #[test]
    fn positions_of_the_merged_text_are_dropped() {
        assert_eq!(without_position("line 3, column 1: unknown field `x`"), "unknown field `x`");
        assert_eq!(without_position("train.iterations must be positive"), "train.iterations must be positive");
    }

    #[test]
    fn the_seed_and_the_name_land_in_the_config() {
        let over: toml::Table = toml::from_str("train = { iterations = 7 }").unwrap();
        let cfg = resolve("bob", None, &over, Some(1_000_002), Path::new(".")).unwrap();
        assert_eq!((cfg.name.as_str(), cfg.capture.population_seed, cfg.train.iterations), ("bob", Some(1_000_002), 7));
        assert_eq!(cfg.train.lambda_dssim, FitConfig::demo().train.lambda_dssim);
    }
}
