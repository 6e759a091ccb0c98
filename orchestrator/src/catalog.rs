//! The environments, methods and stages the project's workers implement.
//!
//! The list lives once, in `python_workers/sweep_workers/catalog.json`: the
//! workers dispatch on it and sweep validates experiment files against it,
//! so a name can't be known to one side and not the other.

use std::path::Path;

use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
pub struct Catalog {
    pub protocol: u32,
    #[serde(deserialize_with = "keys")]
    pub envs: Vec<String>,
    pub methods: Vec<Method>,
    #[serde(deserialize_with = "keys")]
    pub stages: Vec<String>,
    /// Each job kind's parameter schema (`collect`, `train/r4`, …), as the
    /// workers export it (`python -m sweep_workers schema`).
    #[serde(default)]
    pub params: crate::config::params::Schemas,
    /// What `protocol: paper | reference` picks, by job kind (`r4`,
    /// `env_reward/offline`, …) and parameter path, for `plan --explain`.
    #[serde(default)]
    pub protocol_choices: std::collections::BTreeMap<
        String,
        std::collections::BTreeMap<String, std::collections::BTreeMap<String, serde_json::Value>>,
    >,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Method {
    pub name: String,
    /// The stages this method takes part in.
    pub stages: Vec<String>,
}

fn keys<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
    let map = serde_json::Map::<String, serde_json::Value>::deserialize(d)?;
    Ok(map.keys().cloned().collect())
}

impl Catalog {
    pub fn read(path: &Path) -> Result<Catalog, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read the workers' catalog {}: {e}", path.display()))?;
        serde_json::from_str(&text)
            .map_err(|e| format!("the workers' catalog {} is invalid: {e}", path.display()))
    }

    pub fn method_names(&self) -> Vec<&str> {
        self.methods.iter().map(|m| m.name.as_str()).collect()
    }
}
