//! The studio config (`studio.toml`): the devices, performer, character, sinks and recording folder of a session
//! in one file, for `mocapd run --config FILE` (and `demo --config FILE`).
//!
//! Flags given on the command line beat the file, key by key; the file beats the flags' defaults. Relative file
//! paths (calibration, character, map, export, recording folder) resolve against the config file's folder;
//! device paths (`exo`, a glove's `path`) are taken as written. Unknown keys are errors, as are bad values: both
//! name the file, the line, the key and the problem on one line.

use crate::cli::{Given, LiveCharacterArgs, RunArgs, SinkArgs};
use crate::live::GloveSpec;
use anyhow::bail;
use mocap_drivers::{GloveModel, Hand};
use serde::{Deserialize, Deserializer};
use std::path::{Path, PathBuf};

/// Where the web sink listens when `[sinks.web]` gives no `listen` (as `--web` without a value).
pub const DEFAULT_WEB_LISTEN: &str = "127.0.0.1:8765";

/// A whole `studio.toml`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudioConfig {
    #[serde(default)]
    pub devices: Devices,
    #[serde(default)]
    pub performer: Performer,
    #[serde(default)]
    pub character: CharacterSection,
    #[serde(default)]
    pub sinks: SinksSection,
    #[serde(default)]
    pub recording: Recording,
}

/// `[devices]`: the suit's port and the gloves.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Devices {
    /// The suit's serial port (`--exo`).
    pub exo: Option<String>,
    /// Full scale of OpenGloves boards (`--glove-full-scale`).
    pub glove_full_scale: Option<u16>,
    /// `[[devices.glove]]`, one per glove (`--glove`).
    #[serde(default)]
    pub glove: Vec<GloveEntry>,
}

/// One `[[devices.glove]]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GloveEntry {
    #[serde(deserialize_with = "parsed")]
    pub model: GloveModel,
    /// A serial port, a hidraw path or `auto`.
    pub path: String,
    #[serde(default, deserialize_with = "parsed_opt")]
    pub hand: Option<Hand>,
}

/// `[performer]`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Performer {
    /// Written into the take's `/meta` as `performer_name`.
    pub name: Option<String>,
    /// A stored calibration (`--calibration`).
    pub calibration: Option<PathBuf>,
}

/// `[character]`: live retargeting (`--character`, `--map`, `--export`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CharacterSection {
    pub path: Option<PathBuf>,
    pub map: Option<PathBuf>,
    pub export: Option<PathBuf>,
}

/// `[sinks.*]`: a sink's table turns it on.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SinksSection {
    pub vmc: Option<VmcSection>,
    pub web: Option<WebSection>,
    pub rokoko: Option<RokokoSection>,
    pub vrchat: Option<VrchatSection>,
    pub ros2: Option<Ros2Section>,
}

/// `[sinks.ros2]` (`--ros2`, `--ros2-domain`, `--ros2-namespace`, `--ros2-rate`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Section {
    pub domain: Option<u16>,
    pub namespace: Option<String>,
    #[serde(default, deserialize_with = "rate_hz")]
    pub rate: Option<f32>,
}

/// `[sinks.rokoko]` (`--rokoko`, `--rokoko-rate`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RokokoSection {
    pub target: Option<String>,
    #[serde(default, deserialize_with = "rokoko_rate_hz")]
    pub rate: Option<f32>,
}

/// `[sinks.vrchat]` (`--vrchat`, `--vrchat-rate`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VrchatSection {
    pub target: Option<String>,
    #[serde(default, deserialize_with = "rate_hz")]
    pub rate: Option<f32>,
}

/// `[sinks.vmc]` (`--vmc`, `--vmc-rate`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VmcSection {
    pub target: Option<String>,
    #[serde(default, deserialize_with = "rate_hz")]
    pub rate: Option<f32>,
}

/// `[sinks.web]` (`--web`, `--web-token`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WebSection {
    pub listen: Option<String>,
    pub token: Option<String>,
}

/// `[recording]` (`--record-dir`; `record = true` records from the start into a new take there).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    pub folder: Option<PathBuf>,
    #[serde(default)]
    pub record: bool,
}

/// A rate in frames per second: finite, above 0, at most 1000 (what the VMC sender accepts).
fn rate_hz<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f32>, D::Error> {
    let r = f32::deserialize(d)?;
    if r.is_finite() && r > 0.0 && r <= 1000.0 {
        Ok(Some(r))
    } else {
        Err(serde::de::Error::custom(format!(
            "{r} is not a rate: give 0 < HZ <= 1000"
        )))
    }
}

/// A Rokoko rate: as [`rate_hz`], at most 100 (Blender's receiver reads at most 100 datagrams a second).
fn rokoko_rate_hz<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f32>, D::Error> {
    let r = rate_hz(d)?;
    match r {
        Some(v) if v > crate::sinks::rokoko::MAX_RATE_HZ => Err(serde::de::Error::custom(format!(
            "{v}: give 0 < HZ <= 100 (Blender's receiver reads at most 100 datagrams a second)"
        ))),
        _ => Ok(r),
    }
}

fn parsed<'de, D: Deserializer<'de>, T: std::str::FromStr<Err = String>>(
    d: D,
) -> Result<T, D::Error> {
    let s = String::deserialize(d)?;
    s.parse().map_err(serde::de::Error::custom)
}

fn parsed_opt<'de, D: Deserializer<'de>, T: std::str::FromStr<Err = String>>(
    d: D,
) -> Result<Option<T>, D::Error> {
    parsed(d).map(Some)
}

impl StudioConfig {
    /// Reads and checks a config file; relative paths in it become relative to its folder.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = crate::files::read_text(path, crate::files::MAX_TOML_BYTES)?;
        let mut cfg = Self::parse(&text).map_err(|e| anyhow::anyhow!("{}{e}", path.display()))?;
        let base = path.parent().unwrap_or(Path::new(""));
        cfg.resolve_paths(base);
        Ok(cfg)
    }

    /// Parses config text; the error is `:LINE: [TABLE] KEY: PROBLEM` (to follow the file's name).
    pub fn parse(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| describe(text, &e))
    }

    /// Joins every relative file path onto `base`.
    pub fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut Option<PathBuf>| {
            if let Some(x) = p {
                if x.is_relative() {
                    *x = base.join(&*x);
                }
            }
        };
        fix(&mut self.performer.calibration);
        fix(&mut self.character.path);
        fix(&mut self.character.map);
        fix(&mut self.character.export);
        fix(&mut self.recording.folder);
    }

    /// The gloves as `--glove` specs.
    pub fn gloves(&self) -> Vec<GloveSpec> {
        self.devices
            .glove
            .iter()
            .map(|g| GloveSpec {
                model: g.model,
                path: g.path.clone(),
                hand: g.hand,
                full_scale: match g.model {
                    GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => 254,
                    _ => 4095,
                },
            })
            .collect()
    }

    /// Fills what the command line of `run` left out from the file (see the module doc).
    pub fn apply_run(&self, args: &mut RunArgs, given: &Given) -> anyhow::Result<()> {
        if args.exo.is_none() {
            args.exo = self.devices.exo.clone();
        }
        if !given.has("glove_full_scale") {
            if let Some(v) = self.devices.glove_full_scale {
                args.glove_full_scale = v;
            }
        }
        // Gloves on the command line replace the file's list (a glove is not one key among many).
        if args.glove.is_empty() {
            args.glove = self.gloves();
        }
        if args.calibration.is_none() {
            args.calibration = self.performer.calibration.clone();
        }
        if args.performer.is_none() {
            args.performer = self.performer.name.clone();
        }
        self.apply_character(&mut args.retarget)?;
        self.apply_sinks(&mut args.sinks, given);
        if args.record_dir.is_none() {
            args.record_dir = self.recording.folder.clone();
        }
        if args.record.is_none() && self.recording.record {
            args.record_new = true;
        }
        Ok(())
    }

    /// `[character]` where the command line gave no `--character`: a `--character` on the command line drops
    /// the whole section (its map and export belong to the file's character).
    pub fn apply_character(&self, args: &mut LiveCharacterArgs) -> anyhow::Result<()> {
        if args.character.is_some() {
            return Ok(());
        }
        let c = &self.character;
        if c.path.is_none() && (c.map.is_some() || c.export.is_some()) {
            bail!("[character] map and export need path (the character they belong to)");
        }
        args.character = c.path.clone();
        if args.map.is_none() {
            args.map = c.map.clone();
        }
        if args.export.is_none() {
            args.export = c.export.clone();
        }
        Ok(())
    }

    /// `[sinks.*]` under the sink flags: a flag given beats the file's key.
    pub fn apply_sinks(&self, args: &mut SinkArgs, given: &Given) {
        if let Some(v) = &self.sinks.vmc {
            if args.vmc.is_none() {
                args.vmc = Some(
                    v.target
                        .clone()
                        .unwrap_or_else(|| crate::sinks::vmc::DEFAULT_TARGET.into()),
                );
            }
            if let (Some(rate), false) = (v.rate, given.has("vmc_rate")) {
                args.vmc_rate = rate;
            }
        }
        if let Some(w) = &self.sinks.web {
            if args.web.is_none() {
                args.web = Some(
                    w.listen
                        .clone()
                        .unwrap_or_else(|| DEFAULT_WEB_LISTEN.into()),
                );
            }
            if args.web_token.is_none() {
                args.web_token = w.token.clone();
            }
        }
        if let Some(r) = &self.sinks.rokoko {
            if args.rokoko.is_none() {
                args.rokoko = Some(
                    r.target
                        .clone()
                        .unwrap_or_else(|| crate::sinks::rokoko::DEFAULT_TARGET.into()),
                );
            }
            if let (Some(rate), false) = (r.rate, given.has("rokoko_rate")) {
                args.rokoko_rate = rate;
            }
        }
        if let Some(v) = &self.sinks.vrchat {
            if args.vrchat.is_none() {
                args.vrchat = Some(
                    v.target
                        .clone()
                        .unwrap_or_else(|| crate::sinks::vrchat::DEFAULT_TARGET.into()),
                );
            }
            if let (Some(rate), false) = (v.rate, given.has("vrchat_rate")) {
                args.vrchat_rate = rate;
            }
        }
        if let Some(r) = &self.sinks.ros2 {
            args.ros2 = true;
            if let (Some(d), false) = (r.domain, given.has("ros2_domain")) {
                args.ros2_domain = d;
            }
            args.ros2_namespace = args.ros2_namespace.take().or(r.namespace.clone());
            args.ros2_rate = args.ros2_rate.or(r.rate);
        }
        if args.performer.is_none() {
            args.performer = self.performer.name.clone();
        }
    }
}

/// Checks that what `run` needs is there once flags and file are merged.
pub fn require_exo(args: &RunArgs) -> anyhow::Result<&str> {
    match &args.exo {
        Some(p) => Ok(p),
        None if args.config.is_some() => {
            bail!("no suit port: give --exo PORT or `exo = \"PORT\"` under [devices] in the config")
        }
        None => bail!("no suit port: give --exo PORT or --config FILE with [devices] exo"),
    }
}

/// One line for a TOML error: `:LINE: [TABLE] KEY: PROBLEM`.
fn describe(text: &str, e: &toml::de::Error) -> String {
    let problem = e.message().replace("unknown field", "unknown key");
    let problem = problem.lines().next().unwrap_or("").trim();
    let Some(span) = e.span() else {
        return format!(": {problem}");
    };
    let start = span.start.min(text.len());
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[start..].find('\n').map_or(text.len(), |i| start + i);
    let line_no = text[..start].matches('\n').count() + 1;
    let line = &text[line_start..line_end];
    let key = line
        .split_once('=')
        .map(|(k, _)| k.trim().trim_matches('"').to_string())
        .filter(|k| !k.is_empty() && !k.starts_with('['));
    let header = |l: &str| {
        let l = l.split('#').next().unwrap_or("").trim();
        l.starts_with('[')
            .then(|| l.trim_matches(|c| c == '[' || c == ']').trim().to_string())
    };
    let table = header(line).or_else(|| text[..line_start].lines().rev().find_map(header));
    let mut out = format!(":{line_no}:");
    if let Some(t) = table {
        out += &format!(" [{t}]");
    }
    if let Some(k) = key {
        out += &format!(" {k}:");
    }
    format!("{out} {problem}")
}

#[cfg(test)]
mod tests;
