//! The command line: `synth`, `run`, `replay`, `export`, `eval`, `retarget`, `devices`, `demo`, `calibrate`, `udev-rules` (a contract: tools and checks
//! call these exactly as documented in the README).

use crate::offline;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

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
    /// Serial ports, HID devices and USB devices (manufacturer, product, serial), with VID:PID and the driver
    /// that would claim each.
    Devices(DevicesArgs),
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
        #[arg(long, conflicts_with_all = ["vmc", "web", "rokoko", "vrchat", "ros2"])]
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
    /// Publish on ROS 2 (DDS): <namespace>/<performer>/joint_states, robot_description (URDF), diagnostics, and /tf.
    #[arg(long)]
    pub ros2: bool,
    /// The DDS domain (ROS_DOMAIN_ID) for --ros2 and --from-ros2.
    #[arg(long, value_name = "ID", default_value_t = 0)]
    pub ros2_domain: u16,
    /// The ROS 2 namespace the performer's topics go under (default /mocap).
    #[arg(long, value_name = "NS")]
    pub ros2_namespace: Option<String>,
    /// ROS 2 poses per second at most (default 100).
    #[arg(long, value_name = "HZ")]
    pub ros2_rate: Option<f32>,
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
    /// Take the poses from ROS 2 instead of devices: the /tf and robot_description another mocapd publishes
    /// with --ros2 under PREFIX (/mocap/<performer>), on --ros2-domain; they drive the sinks, --character, --record.
    #[arg(long, value_name = "PREFIX", conflicts_with_all = ["exo", "glove"])]
    pub from_ros2: Option<String>,
    /// Stop after N seconds (default: until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f32>,
    /// Use a stored calibration instead of the T-pose hold.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Print no status lines.
    #[arg(long)]
    pub quiet: bool,
    /// When no port matches --exo yet, wait for one to appear (hot-plug: the port's folder watched, USB arrivals,
    /// a 250 ms poll as fallback) instead of failing; --seconds bounds the wait, then counts from the connection.
    #[arg(long)]
    pub wait_for_suit: bool,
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

/// `mocapd devices` flags (each one adds to the listing).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct DevicesArgs {
    /// After the list, print arrivals and departures as they happen (USB devices through libusb hot-plug where
    /// there is USB; serial and HID nodes in /dev through inotify) until Ctrl-C.
    #[arg(long)]
    pub watch: bool,
    /// Also watch this folder's entries (every name, not only device nodes); implies --watch. Repeatable.
    #[arg(long, value_name = "DIR")]
    pub watch_dir: Vec<PathBuf>,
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
            let gloves = offline::commands::glove_synth(
                left_hand.as_deref(),
                right_hand.as_deref(),
                glove,
                glove_full_scale,
            )?;
            offline::synth_take(&motion, &out, rate, seed, seconds, gloves)
        }
        Command::Replay {
            take,
            export,
            character,
            map,
            partial,
            out,
            calibration,
        } => offline::replay(
            &take,
            offline::ReplayRequest {
                export: export.as_deref(),
                character: character.as_deref().map(|c| (c, map.as_deref(), partial)),
                out: out.as_deref(),
                calibration: calibration.as_deref(),
            },
        ),
        Command::Retarget {
            motion,
            character,
            out,
            map,
            partial,
        } => {
            offline::character::retarget_motion(&motion, &character, &out, map.as_deref(), partial)
        }
        Command::Export { take, out } => offline::export_take(&take, &out),
        Command::Eval {
            take,
            json,
            character: None,
            ..
        } => offline::eval_take(&take, json),
        Command::Eval {
            take,
            json,
            character: Some(character),
            map,
            partial,
        } => offline::character::eval_character(&take, &character, map.as_deref(), partial, json),
        Command::Run(args) => {
            let mut plan = plan::run_plan(&args, given)?;
            if let crate::capture::Record::To(r) = &plan.record {
                crate::formats::outfile::check(r, crate::formats::outfile::TAKE, "--record")?;
            }
            if let Some(prefix) = args.from_ros2.clone() {
                let n = (plan.seconds.unwrap_or(60.0).max(1.0) * 250.0) as usize;
                let live = plan
                    .character
                    .as_ref()
                    .map(|c| c.live(None, n, plan.quiet))
                    .transpose()?;
                let sinks = crate::capture::start_sinks(plan.sinks.clone())?;
                let record = match &plan.record {
                    crate::capture::Record::Off => None,
                    crate::capture::Record::To(p) => Some(p.clone()),
                    crate::capture::Record::NewTake => Some(crate::recording::new_take_in(
                        plan.record_dir
                            .as_deref()
                            .unwrap_or(std::path::Path::new(".")),
                    )?),
                };
                let o = crate::ros2::source::FromRos2 {
                    prefix,
                    domain: plan.sinks.ros2_domain,
                    seconds: plan.seconds,
                    record,
                    quiet: plan.quiet,
                };
                return crate::ros2::source::run_from(
                    &o,
                    sinks,
                    live,
                    crate::capture::interrupt_flag(),
                );
            }
            plan::load_stored(&mut plan)?;
            crate::capture::run(&plan)
        }
        Command::Devices(args) => crate::capture::devices(args.watch, &args.watch_dir),
        Command::Calibrate {
            glove,
            out,
            glove_full_scale,
            step_timeout,
        } => {
            crate::formats::outfile::check(&out, crate::formats::outfile::CALIBRATION, "--out")?;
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
                crate::formats::outfile::check(r, crate::formats::outfile::TAKE, "--record")?;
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
