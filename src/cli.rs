//! The command line: `synth`, `run`, `replay`, `export`, `eval`, `retarget`, `devices`, `demo`, `calibrate`, `udev-rules` (a contract: tools and checks
//! call these exactly as documented in the README).

use crate::bvh::Bvh;
use crate::eval;
use crate::export::{self, TimedPose};
use crate::layout::SuitLayout;
use crate::pipeline;
use crate::recording::{self, Take, TakeWriter};
use crate::solver::{Calibration, SolverConfig, BONES};
use crate::synth::{self, SynthOptions};
use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use glam::{Quat, Vec3};
use std::path::{Path, PathBuf};

pub mod plan;

#[derive(Parser, Debug)]
#[command(
    name = "mocapd",
    version,
    about = "Motion-capture daemon: EXO-1 suits in, solved poses out"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Live capture from a suit on PORT.
    Run(RunArgs),
    /// Re-solve a take from its recorded raw bytes (same decoder and solver as live).
    Replay {
        take: PathBuf,
        /// Write the re-solved poses as BVH or FBX (with --character: on the character, as .glb, .gltf, .bvh or .fbx).
        #[arg(long)]
        export: Option<PathBuf>,
        /// Retarget the exported poses onto this character (glTF/GLB or BVH).
        #[arg(long, requires = "export")]
        character: Option<PathBuf>,
        /// Bone mapping overrides for --character (TOML).
        #[arg(long, requires = "character")]
        map: Option<PathBuf>,
        /// Retarget even if core body bones (hips, spine, neck, head, shoulders, arms, hands, legs, feet)
        /// did not map; without it that is an error.
        #[arg(long, requires = "character")]
        partial: bool,
        /// Write a copy of the take with the re-solved poses and calibration added.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Use a stored calibration (JSON written by a take's /calibration) instead of the T-pose hold.
        #[arg(long)]
        calibration: Option<PathBuf>,
    },
    /// The recorded poses as BVH or FBX by OUT's extension (performer skeleton, humanoid names, Y up, metres, uniform timeline).
    Export {
        take: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Solved poses against the ground truth: per-bone direction error and root trajectory error. With
    /// --character: the retarget quality on that character (foot skate, contact height, end-effector error,
    /// joint-limit violations), the performer's own figures beside it.
    Eval {
        take: PathBuf,
        #[arg(long)]
        json: bool,
        /// Retarget the take's re-solved poses onto this character (glTF/GLB or BVH) and report the quality.
        #[arg(long)]
        character: Option<PathBuf>,
        /// Bone mapping overrides for --character (TOML).
        #[arg(long, requires = "character")]
        map: Option<PathBuf>,
        /// Retarget even if core body bones (hips, spine, neck, head, shoulders, arms, hands, legs, feet)
        /// did not map; without it that is an error.
        #[arg(long, requires = "character")]
        partial: bool,
    },
    /// Retarget a motion clip onto a character and export it on the character's own skeleton.
    Retarget {
        motion: PathBuf,
        /// The target character: glTF/GLB (skinned) or BVH.
        #[arg(long)]
        character: PathBuf,
        /// Output: .glb or .gltf (the character with the animation added), .bvh (its skeleton) or .fbx.
        #[arg(long)]
        out: PathBuf,
        /// Bone mapping overrides (TOML: [bones] LeftUpperArm = "joint", [pose] ...).
        #[arg(long)]
        map: Option<PathBuf>,
        /// Retarget even if core body bones (hips, spine, neck, head, shoulders, arms, hands, legs, feet)
        /// did not map; without it that is an error.
        #[arg(long)]
        partial: bool,
    },
    /// Write the byte stream a suit would send if its wearer performed MOTION.
    Synth {
        motion: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 240)]
        rate: u16,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Use only the first N seconds of the clip.
        #[arg(long)]
        seconds: Option<f32>,
        /// Leap Motion hand recording (leapjs-playback JSON) for a glove on the left hand.
        #[arg(long, value_name = "L.json")]
        left_hand: Option<PathBuf>,
        /// Leap Motion hand recording for a glove on the right hand.
        #[arg(long, value_name = "R.json")]
        right_hand: Option<PathBuf>,
        /// Glove model: 5dt14, 5dt5, cyberglove22, cyberglove18 or opengloves.
        #[arg(long, value_name = "MODEL")]
        glove: Option<mocap_drivers::GloveModel>,
        /// Full scale of an OpenGloves board: 4095 (ESP32) or 1023 (AVR).
        #[arg(long, default_value_t = 4095)]
        glove_full_scale: u16,
    },
    /// Serial ports and HID devices, with VID:PID and the driver that would claim each.
    Devices,
    /// Guided glove calibration: open flat hands, fists, spread hands, held steady; writes a file for --calibration.
    Calibrate {
        /// A glove: MODEL:PATH[:left|right] as for `run`.
        #[arg(long, value_name = "MODEL:PATH", required = true)]
        glove: Vec<crate::capture::GloveSpec>,
        /// Where to write the calibration (JSON).
        #[arg(long)]
        out: PathBuf,
        /// Full scale of OpenGloves boards: 4095 (ESP32) or 1023 (AVR).
        #[arg(long, default_value_t = 4095)]
        glove_full_scale: u16,
        /// Give up on a pose after this many seconds.
        #[arg(long, default_value_t = 30.0)]
        step_timeout: f32,
    },
    /// A virtual suit on a pseudo-terminal replays a bundled recording; the daemon captures it as `run` would,
    /// streaming to every sink at its default target unless sink flags (or --no-sinks) say otherwise.
    Demo {
        #[arg(long)]
        seconds: Option<f32>,
        /// Where to write the take (default: demo-take.mcap in the current folder, or a new take in --record-dir).
        #[arg(long)]
        record: Option<PathBuf>,
        /// Folder for takes started from the page or by [recording] record = true, named take-YYYYMMDD-HHMMSS.mcap
        /// (UTC); default: the current folder.
        #[arg(long, value_name = "DIR")]
        record_dir: Option<PathBuf>,
        /// Studio config (TOML): its [character], [sinks] and [recording] apply; flags override it.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Stream to no sink (by default the demo turns every sink on at its default target).
        #[arg(long, conflicts_with_all = ["vmc", "web", "rokoko", "vrchat"])]
        no_sinks: bool,
        /// The recording the virtual suit plays (default: the bundled walk).
        #[arg(long)]
        take: Option<PathBuf>,
        #[command(flatten)]
        retarget: LiveCharacterArgs,
        #[command(flatten)]
        sinks: SinkArgs,
    },
    /// Print udev rules giving a non-root user the suit's and gloves' ports.
    UdevRules,
}

/// Where live poses are streamed.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SinkArgs {
    /// Send poses over the VMC protocol (OSC/UDP) to HOST:PORT (default 127.0.0.1:39539).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = crate::sinks::vmc::DEFAULT_TARGET)]
    pub vmc: Option<String>,
    /// VMC frames per second at most (each pose on arrival; the newest waiting one when the rate allows).
    #[arg(long, value_name = "HZ", default_value_t = crate::sinks::vmc::DEFAULT_RATE_HZ)]
    pub vmc_rate: f32,
    /// Serve the live feed (Foxglove WebSocket, foxglove.websocket.v1) and the browser page on HOST:PORT (default 127.0.0.1:8765).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = crate::sinks::web::DEFAULT_LISTEN)]
    pub web: Option<String>,
    /// Token clients must present (query `?token=` or header `Authorization: Bearer`); required when --web listens beyond loopback.
    #[arg(long, value_name = "TOKEN")]
    pub web_token: Option<String>,
    /// Stream Rokoko Studio Live JSON (v3, LZ4 frames over UDP) to HOST:PORT (default 127.0.0.1:14043): Rokoko's
    /// Unreal, Unity, Blender, Maya and Cinema 4D plugins and Warudo receive it as if from Rokoko Studio.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = crate::sinks::rokoko::DEFAULT_TARGET)]
    pub rokoko: Option<String>,
    /// Rokoko frames per second (at most 100: Blender's receiver reads at most 100 a second).
    #[arg(long, value_name = "HZ", default_value_t = crate::sinks::rokoko::DEFAULT_RATE_HZ)]
    pub rokoko_rate: f32,
    /// Send VRChat OSC trackers (hips, chest, ankles, knees, elbows, head) to HOST:PORT (default 127.0.0.1:9000).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = crate::sinks::vrchat::DEFAULT_TARGET)]
    pub vrchat: Option<String>,
    /// VRChat tracker updates per second.
    #[arg(long, value_name = "HZ", default_value_t = crate::sinks::vrchat::DEFAULT_RATE_HZ)]
    pub vrchat_rate: f32,
    /// The performer's name for the sinks that carry one (the Rokoko actor): the config's `[performer] name`.
    #[arg(skip)]
    pub performer: Option<String>,
}

impl SinkArgs {
    /// Every sink at its default target, VMC at its default rate (what `demo` streams to without sink flags).
    pub fn all_defaults() -> Self {
        let mut s = SinkArgs {
            vmc_rate: crate::sinks::vmc::DEFAULT_RATE_HZ,
            rokoko_rate: crate::sinks::rokoko::DEFAULT_RATE_HZ,
            vrchat_rate: crate::sinks::vrchat::DEFAULT_RATE_HZ,
            ..SinkArgs::default()
        };
        s.fill_defaults();
        s
    }

    /// Turns on every sink that is off, at its default target (one line per sink).
    pub fn fill_defaults(&mut self) {
        self.vmc
            .get_or_insert_with(|| crate::sinks::vmc::DEFAULT_TARGET.into());
        self.web
            .get_or_insert_with(|| crate::sinks::web::DEFAULT_LISTEN.into());
        self.rokoko
            .get_or_insert_with(|| crate::sinks::rokoko::DEFAULT_TARGET.into());
        self.vrchat
            .get_or_insert_with(|| crate::sinks::vrchat::DEFAULT_TARGET.into());
    }

    /// Whether any sink is on.
    pub fn any(&self) -> bool {
        self.vmc.is_some() || self.web.is_some() || self.rokoko.is_some() || self.vrchat.is_some()
    }

    /// Turns every sink off (`--no-sinks`).
    pub fn clear(&mut self) {
        self.vmc = None;
        self.web = None;
        self.rokoko = None;
        self.vrchat = None;
    }
}

/// Live retargeting options of `run` and `demo`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct LiveCharacterArgs {
    /// Retarget every pose live onto this character (glTF/GLB or BVH), through IK; prints the bone mapping at
    /// the start and the retarget quality at the end.
    #[arg(long)]
    pub character: Option<PathBuf>,
    /// Bone mapping overrides for --character (TOML).
    #[arg(long, requires = "character")]
    pub map: Option<PathBuf>,
    /// At the end, write the live-retargeted take on the character (.glb, .gltf, .bvh or .fbx).
    #[arg(long, requires = "character")]
    pub export: Option<PathBuf>,
    /// Retarget even if core body bones did not map; without it that is an error.
    #[arg(long)]
    pub partial: bool,
}

impl LiveCharacterArgs {
    /// The live retarget these options ask for (loads and maps the character now), if any.
    pub fn live(
        &self,
        performer: Option<crate::humanoid::Proportions>,
        expected_poses: usize,
        quiet: bool,
    ) -> anyhow::Result<Option<crate::retarget::LiveRetarget>> {
        let Some(character) = &self.character else {
            return Ok(None);
        };
        crate::retarget::LiveRetarget::new(crate::retarget::LiveRetargetOptions {
            character: character.clone(),
            map: self.map.clone(),
            export: self.export.clone(),
            partial: self.partial,
            performer,
            expected_poses,
            quiet,
        })
        .map(Some)
    }
}

#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// Studio config (TOML): devices, performer, character, sinks, recording folder; flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Serial port of the suit: a path (/dev/ttyACM0), a glob over one folder ('/dev/ttyACM*') or `auto` (USB
    /// 1209:0001); looked up again on every reconnect, and the suit is recognised by its IDENT serial. Required
    /// unless the config's [devices] exo gives it.
    #[arg(long)]
    pub exo: Option<String>,
    /// Record the take to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Folder for takes started from the page or by [recording] record = true, named take-YYYYMMDD-HHMMSS.mcap
    /// (UTC); default: the current folder.
    #[arg(long, value_name = "DIR")]
    pub record_dir: Option<PathBuf>,
    /// Record from the start into a new take in `record_dir` (the config's `[recording] record = true`).
    #[arg(skip)]
    pub record_new: bool,
    /// The performer's name, for the take's `/meta` (the config's `[performer] name`).
    #[arg(skip)]
    pub performer: Option<String>,
    /// Stop after N seconds (default: until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f32>,
    /// Use a stored calibration instead of the T-pose hold.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Print no status lines.
    #[arg(long)]
    pub quiet: bool,
    /// A data glove: MODEL:PATH[:left|right], MODEL one of 5dt14, 5dt5, cyberglove22, cyberglove18, opengloves;
    /// PATH a serial port, a hidraw path, or `auto` to find it by USB id. Give it once per hand (the first glove
    /// without a hand is the left one).
    #[arg(long, value_name = "MODEL:PATH")]
    pub glove: Vec<crate::capture::GloveSpec>,
    /// Full scale of OpenGloves boards: 4095 (ESP32) or 1023 (AVR).
    #[arg(long, default_value_t = 4095)]
    pub glove_full_scale: u16,
    #[command(flatten)]
    pub retarget: LiveCharacterArgs,
    #[command(flatten)]
    pub sinks: SinkArgs,
}

/// The arguments the user actually typed (by clap id), so a config file's value can fill in the rest: the merge
/// of flags over `--config` needs to tell a flag's default from a flag given with that same value.
#[derive(Debug, Clone, Default)]
pub struct Given(std::collections::BTreeSet<String>);

impl Given {
    /// The subcommand's arguments that came from the command line.
    pub fn from_matches(m: &clap::ArgMatches) -> Self {
        let mut set = std::collections::BTreeSet::new();
        if let Some((_, sub)) = m.subcommand() {
            for id in sub.ids() {
                if sub.value_source(id.as_str()) == Some(clap::parser::ValueSource::CommandLine) {
                    set.insert(id.as_str().to_owned());
                }
            }
        }
        Given(set)
    }

    /// Parses a command line (as `Cli::try_parse_from`), keeping what was given.
    pub fn parse_from<I, T>(args: I) -> Result<(Cli, Given), clap::Error>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        use clap::{CommandFactory, FromArgMatches};
        let m = Cli::command().try_get_matches_from(args)?;
        Ok((Cli::from_arg_matches(&m)?, Given::from_matches(&m)))
    }

    /// Whether the argument with this clap id (the field name) was on the command line.
    pub fn has(&self, id: &str) -> bool {
        self.0.contains(id)
    }
}

/// Runs a parsed command line as if no argument had been typed: a `--config` file's keys then beat every flag
/// that has a default (see [`main_with`]).
pub fn main(cli: Cli) -> anyhow::Result<()> {
    main_with(cli, &Given::default())
}

/// Runs a parsed command line; `given` says which arguments the user typed (they beat `--config`).
pub fn main_with(cli: Cli, given: &Given) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth {
            motion,
            out,
            rate,
            seed,
            seconds,
            left_hand,
            right_hand,
            glove,
            glove_full_scale,
        } => {
            let gloves = glove_synth(
                left_hand.as_deref(),
                right_hand.as_deref(),
                glove,
                glove_full_scale,
            )?;
            synth_cmd(&motion, &out, rate, seed, seconds, gloves)
        }
        Command::Replay {
            take,
            export,
            character,
            map,
            partial,
            out,
            calibration,
        } => replay_cmd(
            &take,
            export.as_deref(),
            character.as_deref().map(|c| (c, map.as_deref(), partial)),
            out.as_deref(),
            calibration.as_deref(),
        ),
        Command::Retarget {
            motion,
            character,
            out,
            map,
            partial,
        } => retarget_cmd(&motion, &character, &out, map.as_deref(), partial),
        Command::Export { take, out } => export_cmd(&take, &out),
        Command::Eval {
            take,
            json,
            character: None,
            ..
        } => eval_cmd(&take, json),
        Command::Eval {
            take,
            json,
            character: Some(character),
            map,
            partial,
        } => eval_character_cmd(&take, &character, map.as_deref(), partial, json),
        Command::Run(args) => {
            let mut plan = plan::run_plan(&args, given)?;
            if let crate::capture::Record::To(r) = &plan.record {
                crate::outfile::check(r, crate::outfile::TAKE, "--record")?;
            }
            plan::load_stored(&mut plan)?;
            crate::capture::run(&plan)
        }
        Command::Devices => crate::capture::devices(),
        Command::Calibrate {
            glove,
            out,
            glove_full_scale,
            step_timeout,
        } => {
            crate::outfile::check(&out, crate::outfile::CALIBRATION, "--out")?;
            crate::capture::calibrate_cmd(&glove, glove_full_scale, step_timeout, &out)
        }
        Command::Demo {
            seconds,
            record,
            record_dir,
            config,
            no_sinks,
            take,
            retarget,
            sinks,
        } => {
            let file = plan::file(config.as_deref())?;
            if let Some(r) = &record {
                crate::outfile::check(r, crate::outfile::TAKE, "--record")?;
            }
            let plan = file.demo_plan(
                seconds,
                record,
                record_dir,
                take,
                no_sinks,
                &retarget,
                &sinks,
                given,
                config.as_deref(),
            )?;
            crate::capture::demo(&plan)
        }
        Command::UdevRules => {
            print!("{}", crate::capture::UDEV_RULES);
            Ok(())
        }
    }
}

/// The gloves `synth` was asked for: a model and at least one hand clip, or neither.
fn glove_synth(
    left: Option<&Path>,
    right: Option<&Path>,
    model: Option<mocap_drivers::GloveModel>,
    full_scale: u16,
) -> anyhow::Result<Option<synth::GloveSynth>> {
    let Some(model) = model else {
        if left.is_some() || right.is_some() {
            bail!("--left-hand/--right-hand need --glove MODEL (5dt14, 5dt5, cyberglove22, cyberglove18, opengloves)");
        }
        return Ok(None);
    };
    if left.is_none() && right.is_none() {
        bail!("--glove {model} needs --left-hand L.json and/or --right-hand R.json");
    }
    if model == mocap_drivers::GloveModel::OpenGloves && !matches!(full_scale, 1023 | 4095) {
        bail!(
            "--glove-full-scale {full_scale}: OpenGloves boards report 1023 (AVR) or 4095 (ESP32)"
        );
    }
    let mut gs = synth::GloveSynth::new(model);
    gs.full_scale = full_scale;
    gs.left = left.map(crate::leap::load).transpose()?;
    gs.right = right.map(crate::leap::load).transpose()?;
    Ok(Some(gs))
}

fn synth_cmd(
    motion: &Path,
    out: &Path,
    rate: u16,
    seed: u64,
    seconds: Option<f32>,
    gloves: Option<synth::GloveSynth>,
) -> anyhow::Result<()> {
    let bvh = Bvh::from_path(motion)?;
    if rate == 0 || rate > 1000 {
        bail!("--rate {rate}: the suit streams at 1..1000 Hz");
    }
    let mut desc = mocap_drivers::exo1::default_layout();
    desc.ident.rate_hz = rate;
    let opts = SynthOptions {
        rate_hz: rate,
        seed,
        seconds,
        descriptor: desc,
        gloves,
        ..SynthOptions::default()
    };
    let name = motion
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let s = synth::synthesize(&bvh, &name, &opts)
        .with_context(|| format!("synthesizing {}", motion.display()))?;
    let mut command = format!(
        "mocapd synth {} --out {} --rate {rate} --seed {seed}",
        motion.display(),
        out.display()
    );
    if let Some(g) = &opts.gloves {
        command += &format!(" --glove {}", g.model);
    }
    for g in &s.gloves {
        eprintln!(
            "{}: {} {} glove, {} samples at {} Hz from {}",
            g.device,
            g.hand,
            g.model,
            g.truth.len(),
            g.rate_hz,
            g.clip
        );
    }
    crate::outfile::check(out, crate::outfile::TAKE, "--out")?;
    synth::write_take(&s, out, &command)?;
    let bytes: usize = s.chunks.iter().map(|c| c.1.len()).sum();
    eprintln!(
        "{}: {} samples at {rate} Hz ({:.1} s, {} of T-pose hold), {} bytes, clip {} ({}, {} m/unit)",
        out.display(),
        s.truth.len(),
        s.truth.len() as f32 / rate as f32,
        opts.hold_s,
        bytes,
        name,
        s.motion.up_axis,
        s.motion.unit_scale
    );
    Ok(())
}

/// An error as the one line `mocapd` prints: `error: ` and the context chain joined with `: `
/// (`error: FILE: what: cause`), line breaks inside messages turned into spaces, and a context
/// that already ends with its cause's text, or that its cause starts with, not repeated.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text: String = cause
            .to_string()
            .chars()
            .map(|c| if c.is_control() { ' ' } else { c })
            .collect();
        let text = text.trim().to_owned();
        if text.is_empty() || parts.last().is_some_and(|p| p.ends_with(&text)) {
            continue;
        }
        // A context that only names the file its cause names first.
        if parts
            .last()
            .is_some_and(|p| text.starts_with(p.as_str()) && text[p.len()..].starts_with(':'))
        {
            parts.pop();
        }
        parts.push(text);
    }
    format!("error: {}", parts.join(": "))
}

/// A stored calibration file: a take's `/calibration` (suit and gloves), or the gloves alone as
/// `mocapd calibrate` writes them (`{"gloves": [...]}`).
#[derive(Debug, Clone, Default)]
pub struct StoredCalibration {
    pub body: Option<Calibration>,
    pub gloves: Vec<crate::gloves::GloveCalibration>,
}

/// Reads a stored calibration file (see [`StoredCalibration`]).
pub(crate) fn load_calibration(path: Option<&Path>) -> anyhow::Result<StoredCalibration> {
    let Some(p) = path else {
        return Ok(StoredCalibration::default());
    };
    let text = crate::files::read_text(p, crate::files::MAX_JSON_BYTES)?;
    parse_calibration(&text).with_context(|| format!("{}", p.display()))
}

/// Parses a stored calibration's JSON (see [`StoredCalibration`]).
pub fn parse_calibration(text: &str) -> anyhow::Result<StoredCalibration> {
    let v: serde_json::Value = serde_json::from_str(text).context("not JSON")?;
    if v.get("zeros").is_none() {
        if let Some(g) = v.get("gloves") {
            let gloves: Vec<crate::gloves::GloveCalibration> =
                serde_json::from_value(g.clone()).context("not a glove calibration")?;
            for g in &gloves {
                g.validate().context("not a usable glove calibration")?;
            }
            return Ok(StoredCalibration { body: None, gloves });
        }
    }
    let body = Calibration::from_json(&v).context("not a calibration")?;
    body.validate().context("not a usable calibration")?;
    Ok(StoredCalibration {
        gloves: body.gloves.clone(),
        body: Some(body),
    })
}

/// Re-solves the suit and gloves of a take (a stored calibration's gloves apply to the gloves they name).
pub fn resolve(
    take: &Take,
    calibration: Option<Calibration>,
) -> anyhow::Result<pipeline::Replayed> {
    let gloves = calibration
        .as_ref()
        .map(|c| c.gloves.clone())
        .unwrap_or_default();
    resolve_with(
        take,
        StoredCalibration {
            body: calibration,
            gloves,
        },
    )
}

/// As [`resolve`], from a stored calibration file's contents.
pub fn resolve_with(take: &Take, stored: StoredCalibration) -> anyhow::Result<pipeline::Replayed> {
    let mut stored = stored;
    // A take started mid-stream (from the page) has no T-pose hold: it solves with the calibration it recorded.
    let mid_stream = take
        .meta
        .as_ref()
        .and_then(|m| m.get("mid_stream"))
        .and_then(|v| v.as_bool())
        == Some(true);
    if mid_stream && stored.body.is_none() {
        if let Some(c) = take
            .calibration
            .as_ref()
            .and_then(|v| Calibration::from_json(v).ok())
        {
            if stored.gloves.is_empty() {
                stored.gloves = c.gloves.clone();
            }
            stored.body = Some(c);
        }
    }
    let cfg = SolverConfig {
        calibration: stored.body,
        gloves: stored.gloves,
        proportions: performer_of(take),
        ..SolverConfig::default()
    };
    let bar = progress_bar(
        take.devices
            .iter()
            .find(|d| d.name == "exo")
            .map(|d| d.raw.len())
            .unwrap_or(0) as u64,
        "solving",
    );
    let r = pipeline::replay_take(take, cfg, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    Ok(r)
}

/// The performer profile recorded in a take (body measurements an operator entered), if any.
pub fn performer_of(take: &Take) -> Option<crate::humanoid::Proportions> {
    let v = take.meta.as_ref()?.get("performer")?;
    serde_json::from_value(v.clone()).ok()
}

/// Frames between progress bar updates in per-frame loops (the bar is drawn at most a few times a second anyway).
const PROGRESS_EVERY: usize = 256;

/// A progress bar on stderr; hidden when stderr is not a terminal (indicatif's default draw target).
fn progress_bar(len: u64, msg: &'static str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len}")
            .expect("template")
            .progress_chars("=> "),
    );
    bar.set_message(msg);
    bar
}

fn replay_cmd(
    path: &Path,
    export: Option<&Path>,
    character: Option<(&Path, Option<&Path>, bool)>,
    out: Option<&Path>,
    calibration: Option<&Path>,
) -> anyhow::Result<()> {
    // Every input is read before the replay starts, so a bad one fails with nothing else printed.
    if let (None, Some(e)) = (character, export) {
        crate::outfile::check(e, crate::outfile::TAKE_EXPORT, "--export")?;
    }
    if let Some(o) = out {
        crate::outfile::check(o, crate::outfile::TAKE, "--out")?;
    }
    let calibration = load_calibration(calibration)?;
    let loaded = match (character, export) {
        (Some((c, map, partial)), Some(e)) => {
            crate::retarget::check_output(e)?;
            Some(load_character(c, map, partial)?)
        }
        _ => None,
    };
    let take = Take::open(path)?;
    let r = resolve_with(&take, calibration).with_context(|| format!("{}", path.display()))?;
    let d = &r.driver;
    eprintln!(
        "{}: {} poses from {} samples; decode errors {}, lost samples {}, calibration: {}",
        path.display(),
        r.poses.len(),
        d.samples,
        d.decode.errors,
        d.lost_samples,
        r.calibration
            .as_ref()
            .map(|c| c.source.as_str())
            .unwrap_or("none")
    );
    if r.poses.is_empty() {
        bail!(
            "{}: no poses (no descriptor or no samples after the calibration hold)",
            path.display()
        );
    }
    if let Some(e) = export {
        let skel = r.skeleton.as_ref().context("no skeleton")?;
        let rate = r
            .descriptor
            .as_ref()
            .map(|d| d.ident.rate_hz as f64)
            .unwrap_or(240.0);
        if let Some(loaded) = &loaded {
            let (frames, feet) = take_frames(&r, rate)?;
            let name = path
                .file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            return retarget_and_write(
                skel,
                &frames,
                feet.as_deref(),
                1.0 / rate,
                loaded,
                e,
                &name,
            );
        }
        write_bvh(skel, &timed_poses(&r), rate, e)?;
    }
    if let Some(o) = out {
        copy_with_poses(&take, &r, o)?;
        eprintln!("wrote {}", o.display());
    }
    Ok(())
}

fn write_bvh(
    skel: &crate::skeleton::Skeleton,
    timed: &[TimedPose<'_>],
    rate: f64,
    out: &Path,
) -> anyhow::Result<()> {
    let bvh = export::to_bvh(skel, timed, rate)?;
    if crate::outfile::check(out, crate::outfile::TAKE_EXPORT, "the export")? == "fbx" {
        let name = out
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        crate::fbx::write(&bvh, &crate::fbx::FbxOptions::metres(), &name, out)?;
    } else {
        std::fs::write(out, bvh.write()).with_context(|| format!("writing {}", out.display()))?;
    }
    eprintln!(
        "{}: {} frames at {rate} Hz",
        out.display(),
        bvh.num_frames()
    );
    Ok(())
}

/// Writes a copy of a take with re-solved poses, calibration and skeleton.
fn copy_with_poses(take: &Take, r: &pipeline::Replayed, out: &Path) -> anyhow::Result<()> {
    let mut w = TakeWriter::create(out)?;
    if let Some(m) = &take.meta {
        w.write_json(recording::TOPIC_META, 0, m)?;
    }
    for dev in &take.devices {
        let ch = w.add_device(&dev.name, &dev.driver, &dev.port)?;
        for d in &dev.descriptors {
            w.write_descriptor(&ch, 0, d)?;
        }
        for (t, b) in &dev.raw {
            w.write_raw(&ch, *t, b)?;
        }
    }
    if let Some(c) = &r.calibration {
        w.write_json(recording::TOPIC_CALIBRATION, 0, &c.to_json())?;
    }
    if let Some(s) = &r.skeleton {
        w.write_json(recording::TOPIC_SKELETON, 0, &crate::skeleton_json(s))?;
    }
    for t in &take.truth {
        w.write_pose(
            recording::TOPIC_POSE_TRUTH,
            0,
            t.seq,
            t.t_us,
            t.flags,
            t.root,
            &t.rotations,
        )?;
    }
    for (p, &host_ns) in r.poses.iter().zip(&r.host_ns) {
        w.write_pose(
            recording::TOPIC_POSE_SOLVED,
            host_ns,
            p.seq,
            p.t_us,
            p.flags,
            p.root,
            &p.local,
        )?;
    }
    w.finish()?;
    Ok(())
}

/// One frame on a uniform timeline: root, humanoid local rotations.
pub type Frame = (Vec3, Vec<Quat>);

/// The re-solved poses of a take on a uniform timeline at `rate` (root, local rotations), with the suit's
/// foot switches at each frame time (the latest pose at or before it), or `None` when the suit never reported
/// a contact (it sends no foot byte: contact is then detected from the motion).
pub fn take_frames(
    r: &pipeline::Replayed,
    rate: f64,
) -> anyhow::Result<(Vec<Frame>, Option<Vec<u8>>)> {
    let timed = timed_poses(r);
    let timeline = export::timeline(&timed, rate)?;
    let frames = export::resample(&timed, &timeline);
    let feet: Vec<u8> = timeline.iter().map(|f| r.poses[f.a].feet).collect();
    let feet = feet.iter().any(|&b| b != 0).then_some(feet);
    Ok((frames, feet))
}

/// Re-solved poses for the export timeline (suit clock, host time, restarts).
fn timed_poses(r: &pipeline::Replayed) -> Vec<TimedPose<'_>> {
    r.poses
        .iter()
        .zip(&r.host_ns)
        .map(|(p, &host_ns)| TimedPose {
            t_us: p.t_us,
            host_ns: Some(host_ns).filter(|&h| h > 0),
            restart: p.flags & crate::solver::FLAG_GAP != 0,
            root: p.root,
            local: &p.local[..],
        })
        .collect()
}

/// A solved pose of a take, recorded or re-solved.
struct PoseRow {
    seq: u64,
    t_us: u64,
    flags: u32,
    /// Host time of the sample (the take's log time), ns since the UNIX epoch, if known.
    host_ns: Option<u64>,
    root: Vec3,
    local: [Quat; BONES],
}

/// The solved poses of a take: recorded ones when present, else re-solved from the raw bytes.
fn solved_poses(
    take: &Take,
    path: &Path,
) -> anyhow::Result<(
    Vec<PoseRow>,
    crate::skeleton::Skeleton,
    f64,
    pipeline::Replayed,
)> {
    let r = resolve(take, None).with_context(|| format!("{}", path.display()))?;
    let rate = r
        .descriptor
        .as_ref()
        .map(|d| d.ident.rate_hz as f64)
        .unwrap_or(240.0);
    if !take.solved.is_empty() {
        let skel: crate::skeleton::Skeleton = match &take.skeleton {
            Some(v) => serde_json::from_value(v.clone())
                .with_context(|| format!("{}: bad /skeleton", path.display()))?,
            None => r.skeleton.clone().context("no skeleton")?,
        };
        let poses = take
            .solved
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut local = [Quat::IDENTITY; BONES];
                for (d, s) in local.iter_mut().zip(&p.rotations) {
                    *d = *s;
                }
                PoseRow {
                    seq: p.seq,
                    t_us: p.t_us,
                    flags: p.flags,
                    host_ns: take.solved_log_ns.get(i).copied().filter(|&h| h > 0),
                    root: p.root,
                    local,
                }
            })
            .collect();
        return Ok((poses, skel, rate, r));
    }
    eprintln!(
        "{}: no recorded poses; re-solving from the raw bytes",
        path.display()
    );
    let poses = r
        .poses
        .iter()
        .zip(&r.host_ns)
        .map(|(p, &host_ns)| PoseRow {
            seq: p.seq,
            t_us: p.t_us,
            flags: p.flags,
            host_ns: Some(host_ns).filter(|&h| h > 0),
            root: p.root,
            local: p.local,
        })
        .collect();
    let skel = r
        .skeleton
        .clone()
        .context("no skeleton: the take has no complete descriptor")?;
    Ok((poses, skel, rate, r))
}

fn export_cmd(path: &Path, out: &Path) -> anyhow::Result<()> {
    crate::outfile::check(out, crate::outfile::TAKE_EXPORT, "--out")?;
    let take = Take::open(path)?;
    let (poses, skel, rate, _) = solved_poses(&take, path)?;
    if poses.is_empty() {
        bail!("{}: no poses to export", path.display());
    }
    let timed: Vec<TimedPose<'_>> = poses
        .iter()
        .map(|p| TimedPose {
            t_us: p.t_us,
            host_ns: p.host_ns,
            restart: p.flags & crate::solver::FLAG_GAP != 0,
            root: p.root,
            local: &p.local[..],
        })
        .collect();
    write_bvh(&skel, &timed, rate, out)
}

fn eval_cmd(path: &Path, json: bool) -> anyhow::Result<()> {
    let take = Take::open(path)?;
    if take.truth.is_empty() {
        bail!(
            "{}: the take has no ground truth (/pose/truth); only synthesized takes do",
            path.display()
        );
    }
    let (poses, _, _, r) = solved_poses(&take, path)?;
    let desc = r.descriptor.context("no descriptor in the take")?;
    let layout = SuitLayout::from_descriptor(&desc);
    let from = take
        .meta
        .as_ref()
        .and_then(|m| m.get("clip_start_seq"))
        .and_then(|v| v.as_u64())
        .unwrap_or(0);
    let solved: Vec<(u64, Vec3, [Quat; BONES])> =
        poses.iter().map(|p| (p.seq, p.root, p.local)).collect();
    let mut report = eval::evaluate(&solved, &take.truth, &layout, from);
    report.hands = eval::evaluate_hands(&take.hand_truth, &r.gloves);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

/// `eval --character`: the take re-solved from its raw bytes, retargeted through IK, and the quality of the
/// character's motion beside the performer's.
fn eval_character_cmd(
    path: &Path,
    character: &Path,
    map: Option<&Path>,
    partial: bool,
    json: bool,
) -> anyhow::Result<()> {
    let (c, bm) = load_character(character, map, partial)?;
    let take = Take::open(path)?;
    let r = resolve(&take, None).with_context(|| format!("{}", path.display()))?;
    if r.poses.is_empty() {
        bail!("{}: no poses to retarget", path.display());
    }
    let skel = r.skeleton.as_ref().context("no skeleton")?;
    let rate = r
        .descriptor
        .as_ref()
        .map(|d| d.ident.rate_hz as f64)
        .unwrap_or(240.0);
    let (frames, feet) = take_frames(&r, rate)?;
    let report = bm.report(&c).to_text();
    if json {
        eprint!("{report}");
    } else {
        print!("{report}");
    }
    let (_, quality, _) = retarget_frames(skel, &frames, feet.as_deref(), 1.0 / rate, &c, &bm)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&quality)?);
    } else {
        print!("{}", quality.to_text());
    }
    Ok(())
}

/// Loads a character and maps the humanoid onto it (with the mapping file, if any); core bones that did not
/// map are an error unless `partial`.
fn load_character(
    character: &Path,
    map: Option<&Path>,
    partial: bool,
) -> anyhow::Result<(crate::character::Character, crate::bonemap::BoneMap)> {
    let c = crate::character::Character::load(character)?;
    let file = map.map(crate::bonemap::MappingFile::load).transpose()?;
    let bm = crate::bonemap::BoneMap::new(&c, file.as_ref()).with_context(|| match map {
        Some(m) => format!(
            "{}: cannot map the humanoid onto {}",
            m.display(),
            character.display()
        ),
        None => format!("mapping the humanoid onto {}", character.display()),
    })?;
    bm.require_core(&c, partial)
        .with_context(|| format!("{}", character.display()))?;
    Ok((c, bm))
}

/// Retargets `frames` (root, humanoid local rotations; `feet`: the suit's switches per frame) onto a mapped
/// character through the IK stage, measuring the quality. Returns the poses, the figures and the root scale.
fn retarget_frames(
    source: &crate::skeleton::Skeleton,
    frames: &[(Vec3, Vec<Quat>)],
    feet: Option<&[u8]>,
    frame_time: f64,
    c: &crate::character::Character,
    bm: &crate::bonemap::BoneMap,
) -> anyhow::Result<(
    Vec<crate::retarget::CharacterPose>,
    crate::retarget::QualityReport,
    f32,
)> {
    use crate::retarget::{CharacterIk, CharacterPose, QualityMeter, RetargetInput, Retargeter};
    let mut r = Retargeter::new(source, c, bm)
        .with_context(|| format!("preparing the retarget onto {}", c.name))?;
    let mut ik = CharacterIk::new(&r);
    let mut meter = QualityMeter::new(&r, frames.len());
    let mut poses = Vec::with_capacity(frames.len());
    let mut local = [Quat::IDENTITY; BONES];
    let bar = progress_bar(frames.len() as u64, "retargeting");
    for (f, (root, l)) in frames.iter().enumerate() {
        if f % PROGRESS_EVERY == 0 {
            bar.set_position(f as u64);
        }
        for (d, s) in local.iter_mut().zip(l) {
            *d = *s;
        }
        let mut p = CharacterPose {
            local: Vec::new(),
            translated_joint: 0,
            translation: Vec3::ZERO,
        };
        let input = RetargetInput {
            root: *root,
            local: &local,
            feet: feet.and_then(|v| v.get(f).copied()),
            dt: frame_time as f32,
        };
        r.step(&input, &mut p, Some(&mut ik));
        meter.push(&r, &input, &p);
        poses.push(p);
    }
    bar.finish_and_clear();
    Ok((poses, meter.report(Some(ik.stats())), r.scale()))
}

fn retarget_cmd(
    motion: &Path,
    character: &Path,
    out: &Path,
    map: Option<&Path>,
    partial: bool,
) -> anyhow::Result<()> {
    let bvh = Bvh::from_path(motion)?;
    let name = motion
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let m = crate::motion::from_bvh(&bvh, &name, crate::motion::Hinges::default())
        .with_context(|| format!("{}: not usable as humanoid motion", motion.display()))?;
    let mut local = [Quat::IDENTITY; BONES];
    let frames: Vec<(Vec3, Vec<Quat>)> = (0..m.frames())
        .map(|f| {
            m.local(f, &mut local);
            (m.root[f], local.to_vec())
        })
        .collect();
    crate::retarget::check_output(out)?;
    let loaded = load_character(character, map, partial)?;
    retarget_and_write(
        &m.skeleton,
        &frames,
        None,
        m.frame_time,
        &loaded,
        out,
        &name,
    )
}

/// Loads a character and a mapping, prints the mapping report, retargets `frames` (root, humanoid local
/// rotations; `feet`: the suit's foot switches per frame, if any) and writes them on the character (.glb,
/// .gltf or .bvh by the extension of `out`).
#[allow(clippy::too_many_arguments)]
fn retarget_and_write(
    source: &crate::skeleton::Skeleton,
    frames: &[(Vec3, Vec<Quat>)],
    feet: Option<&[u8]>,
    frame_time: f64,
    (c, bm): &(crate::character::Character, crate::bonemap::BoneMap),
    out: &Path,
    name: &str,
) -> anyhow::Result<()> {
    print!("{}", bm.report(c).to_text());
    let (poses, quality, scale) = retarget_frames(source, frames, feet, frame_time, c, bm)?;
    print!("{}", quality.to_text());
    crate::retarget::write_character_take(c, &poses, frame_time, name, out)?;
    eprintln!(
        "{}: {} frames at {:.1} Hz on {} ({} joints, {:.3} character units per metre)",
        out.display(),
        poses.len(),
        1.0 / frame_time,
        c.name,
        c.len(),
        scale
    );
    Ok(())
}
