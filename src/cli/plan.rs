//! The plan of `mocapd run` and `mocapd demo` ([`RunPlan`], [`DemoPlan`]: what capture takes, no clap type in it),
//! made from the command line and the studio config (`studio.toml`): the devices, performer, character, sinks and
//! recording folder of a session in one file, for `mocapd run --config FILE` (and `demo --config FILE`).
//!
//! One merge, for both commands ([`StudioConfig::run_plan`], [`StudioConfig::demo_plan`], sharing
//! [`StudioConfig::sinks_plan`] and [`StudioConfig::character_plan`]): flags given on the command line beat the
//! file, key by key; the file beats the flags' defaults; without `--config` the file is empty. Relative file
//! paths (calibration, character, map, export, recording folder) resolve against the config file's folder;
//! device paths (`exo`, a glove's `path`) are taken as written. Unknown keys are errors, as are bad values: both
//! name the file, the line, the key and the problem on one line.

use crate::capture::{CharacterPlan, DemoPlan, GloveSpec, Record, RunPlan, SinksPlan};
use crate::cli::{Given, LiveCharacterArgs, RunArgs, SinkArgs};
use anyhow::{bail, Context};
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
        let text = crate::formats::files::read_text(path, crate::formats::files::MAX_TOML_BYTES)?;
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
                full_scale: g.model.default_full_scale(),
            })
            .collect()
    }

    /// `run`'s plan: its command line over this file (see the module doc).
    pub fn run_plan(&self, args: &RunArgs, given: &Given) -> anyhow::Result<RunPlan> {
        let character = named(self.character_plan(&args.retarget), args.config.as_deref())?;
        let sinks = self.sinks_plan(&args.sinks, given);
        let glove_full_scale = match (given.has("glove_full_scale"), self.devices.glove_full_scale)
        {
            (false, Some(v)) => v,
            _ => args.glove_full_scale,
        };
        // Gloves on the command line replace the file's list (a glove is not one key among many).
        let mut gloves = if args.glove.is_empty() {
            self.gloves()
        } else {
            args.glove.clone()
        };
        for g in &mut gloves {
            if g.model == GloveModel::OpenGloves {
                g.full_scale = glove_full_scale;
            }
        }
        let record = match &args.record {
            Some(p) => Record::To(p.clone()),
            None if self.recording.record => Record::NewTake,
            None => Record::Off,
        };
        let exo = match (&args.exo, &self.devices.exo) {
            (Some(p), _) | (None, Some(p)) => p.clone(),
            // `--from-ros2` takes its poses from the network: no suit.
            (None, None) if args.from_ros2.is_some() => String::new(),
            (None, None) if args.config.is_some() => {
                bail!("no suit port: give --exo PORT or `exo = \"PORT\"` under [devices] in the config")
            }
            (None, None) => {
                bail!("no suit port: give --exo PORT or --config FILE with [devices] exo")
            }
        };
        Ok(RunPlan {
            exo,
            record,
            record_dir: self.record_dir(&args.record_dir),
            seconds: args.seconds,
            calibration: args
                .calibration
                .clone()
                .or_else(|| self.performer.calibration.clone()),
            stored: Default::default(),
            quiet: args.quiet,
            wait_for_suit: args.wait_for_suit,
            gloves,
            performer: sinks.performer.clone(),
            character,
            sinks,
        })
    }

    /// `demo`'s plan: its command line over this file's `[character]`, `[sinks]` and `[recording]`; with no sink
    /// from either, every sink at its default target unless `no_sinks`.
    #[allow(clippy::too_many_arguments)]
    pub fn demo_plan(
        &self,
        seconds: Option<f32>,
        record: Option<PathBuf>,
        record_dir: Option<PathBuf>,
        take: Option<PathBuf>,
        no_sinks: bool,
        retarget: &LiveCharacterArgs,
        sink_args: &SinkArgs,
        given: &Given,
        config: Option<&Path>,
    ) -> anyhow::Result<DemoPlan> {
        let character = named(self.character_plan(retarget), config)?;
        let mut sinks = self.sinks_plan(sink_args, given);
        if no_sinks {
            sinks = SinksPlan {
                performer: sinks.performer,
                ..SinksPlan::default()
            };
        } else if sinks.vmc.is_none()
            && sinks.web.is_none()
            && sinks.rokoko.is_none()
            && sinks.vrchat.is_none()
        {
            sinks.vmc = Some(crate::sinks::vmc::DEFAULT_TARGET.into());
            sinks.web = Some(crate::sinks::web::DEFAULT_LISTEN.into());
            sinks.rokoko = Some(crate::sinks::rokoko::DEFAULT_TARGET.into());
            sinks.vrchat = Some(crate::sinks::vrchat::DEFAULT_TARGET.into());
        }
        Ok(DemoPlan {
            seconds,
            record,
            record_dir: self.record_dir(&record_dir),
            take,
            character,
            sinks,
        })
    }

    fn record_dir(&self, flag: &Option<PathBuf>) -> Option<PathBuf> {
        flag.clone().or_else(|| self.recording.folder.clone())
    }

    /// `[character]` where the command line gave no `--character`: a `--character` on the command line drops
    /// the whole section (its map and export belong to the file's character).
    pub fn character_plan(
        &self,
        args: &LiveCharacterArgs,
    ) -> anyhow::Result<Option<CharacterPlan>> {
        let c = &self.character;
        let (character, map, export) = match &args.character {
            Some(ch) => (Some(ch.clone()), args.map.clone(), args.export.clone()),
            None => {
                if c.path.is_none() && (c.map.is_some() || c.export.is_some()) {
                    bail!("[character] map and export need path (the character they belong to)");
                }
                (
                    c.path.clone(),
                    args.map.clone().or_else(|| c.map.clone()),
                    args.export.clone().or_else(|| c.export.clone()),
                )
            }
        };
        Ok(character.map(|character| CharacterPlan {
            character,
            map,
            export,
            partial: args.partial,
        }))
    }

    /// `[sinks.*]` under the sink flags: a flag given beats the file's key; a sink's table turns it on.
    pub fn sinks_plan(&self, args: &SinkArgs, given: &Given) -> SinksPlan {
        let mut p = SinksPlan::from(args);
        let on = |flag: &mut Option<String>, file: Option<&String>, default: &str| {
            if flag.is_none() {
                *flag = Some(file.cloned().unwrap_or_else(|| default.into()));
            }
        };
        let rate = |flag: &mut f32, file: Option<f32>, id: &str| {
            if let (Some(r), false) = (file, given.has(id)) {
                *flag = r;
            }
        };
        if let Some(v) = &self.sinks.vmc {
            on(
                &mut p.vmc,
                v.target.as_ref(),
                crate::sinks::vmc::DEFAULT_TARGET,
            );
            rate(&mut p.vmc_rate, v.rate, "vmc_rate");
        }
        if let Some(w) = &self.sinks.web {
            on(&mut p.web, w.listen.as_ref(), DEFAULT_WEB_LISTEN);
            if p.web_token.is_none() {
                p.web_token = w.token.clone();
            }
        }
        if let Some(r) = &self.sinks.rokoko {
            on(
                &mut p.rokoko,
                r.target.as_ref(),
                crate::sinks::rokoko::DEFAULT_TARGET,
            );
            rate(&mut p.rokoko_rate, r.rate, "rokoko_rate");
        }
        if let Some(v) = &self.sinks.vrchat {
            on(
                &mut p.vrchat,
                v.target.as_ref(),
                crate::sinks::vrchat::DEFAULT_TARGET,
            );
            rate(&mut p.vrchat_rate, v.rate, "vrchat_rate");
        }
        if let Some(r) = &self.sinks.ros2 {
            p.ros2 = true;
            if let (Some(d), false) = (r.domain, given.has("ros2_domain")) {
                p.ros2_domain = d;
            }
            p.ros2_namespace = p.ros2_namespace.take().or(r.namespace.clone());
            p.ros2_rate = p.ros2_rate.or(r.rate);
        }
        if p.performer.is_none() {
            p.performer = self.performer.name.clone();
        }
        p
    }
}

/// `run`'s plan from its command line and, with `--config`, the studio config (see [`load_stored`]).
pub fn run_plan(args: &RunArgs, given: &Given) -> anyhow::Result<RunPlan> {
    file(args.config.as_deref())?.run_plan(args, given)
}

/// Loads the plan's stored calibration, if it names one (into `stored`).
pub fn load_stored(plan: &mut RunPlan) -> anyhow::Result<()> {
    let stored = crate::offline::load_calibration(plan.calibration.as_deref())?;
    plan.stored = crate::capture::Calibrations {
        body: stored.body,
        gloves: stored.gloves,
    };
    Ok(())
}

/// The studio config of a `--config` flag (its errors name it), or the empty one.
pub fn file(config: Option<&Path>) -> anyhow::Result<StudioConfig> {
    Ok(config
        .map(StudioConfig::load)
        .transpose()?
        .unwrap_or_default())
}

/// An error about the file's content, named by the file.
fn named<T>(r: anyhow::Result<T>, config: Option<&Path>) -> anyhow::Result<T> {
    match config {
        Some(p) => r.with_context(|| format!("{}", p.display())),
        None => r,
    }
}

/// The sink flags as they are, with no studio config.
impl From<&SinkArgs> for SinksPlan {
    fn from(a: &SinkArgs) -> Self {
        SinksPlan {
            vmc: a.vmc.clone(),
            vmc_rate: a.vmc_rate,
            web: a.web.clone(),
            web_token: a.web_token.clone(),
            rokoko: a.rokoko.clone(),
            rokoko_rate: a.rokoko_rate,
            vrchat: a.vrchat.clone(),
            vrchat_rate: a.vrchat_rate,
            ros2: a.ros2,
            ros2_domain: a.ros2_domain,
            ros2_namespace: a.ros2_namespace.clone(),
            ros2_rate: a.ros2_rate,
            performer: a.performer.clone(),
        }
    }
}

impl From<SinkArgs> for SinksPlan {
    fn from(a: SinkArgs) -> Self {
        SinksPlan::from(&a)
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
