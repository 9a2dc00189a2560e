//! What a capture command is asked to do: the plan `mocapd run` and `mocapd demo` carry out, with the flags and
//! the studio config (`studio.toml`) already merged by the command line (`cli::plan`). Nothing here knows clap.

use super::GloveSpec;
use std::path::PathBuf;

/// `mocapd run`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunPlan {
    /// The suit's port: a path, a glob over one folder or `auto` (looked up again on every reopen).
    pub exo: String,
    pub record: Record,
    /// Folder for takes started from the page (and [`Record::NewTake`]); default the current folder.
    pub record_dir: Option<PathBuf>,
    /// Stop after this many seconds (default: until Ctrl-C).
    pub seconds: Option<f32>,
    /// A stored calibration instead of the T-pose hold: the file asked for.
    pub calibration: Option<PathBuf>,
    /// What it holds, loaded (empty without one).
    pub stored: Calibrations,
    /// No status lines.
    pub quiet: bool,
    /// When no port matches `exo` yet, wait for one to appear (hot-plug) instead of failing.
    pub wait_for_suit: bool,
    /// The gloves, each with its full scale.
    pub gloves: Vec<GloveSpec>,
    /// Written into the take's `/meta` as `performer_name`.
    pub performer: Option<String>,
    /// Live retargeting onto a character.
    pub character: Option<CharacterPlan>,
    pub sinks: SinksPlan,
}

/// A stored calibration, loaded: the suit's and the gloves'.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Calibrations {
    pub body: Option<mocap_solve::solver::Calibration>,
    pub gloves: Vec<mocap_solve::gloves::GloveCalibration>,
}

/// Whether and where `run` records from the start.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum Record {
    #[default]
    Off,
    /// Into this file (refuses to overwrite).
    To(PathBuf),
    /// Into a new `take-YYYYMMDD-HHMMSS.mcap` in the recording folder.
    NewTake,
}

/// `mocapd demo`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DemoPlan {
    pub seconds: Option<f32>,
    /// Where to write the take (default: `demo-take.mcap` in the current folder).
    pub record: Option<PathBuf>,
    pub record_dir: Option<PathBuf>,
    /// The recording the virtual suit plays (default: the bundled walk).
    pub take: Option<PathBuf>,
    pub character: Option<CharacterPlan>,
    pub sinks: SinksPlan,
}

/// Live retargeting: the character and how to map and export it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CharacterPlan {
    pub character: PathBuf,
    /// Bone mapping overrides (TOML).
    pub map: Option<PathBuf>,
    /// At the end, write the live-retargeted take here.
    pub export: Option<PathBuf>,
    /// Retarget even if core body bones did not map.
    pub partial: bool,
}

impl CharacterPlan {
    /// Loads and maps the character (printing the mapping report unless `quiet`).
    pub fn live(
        &self,
        performer: Option<mocap_solve::humanoid::Proportions>,
        expected_poses: usize,
        quiet: bool,
    ) -> anyhow::Result<crate::sinks::retarget::LiveRetarget> {
        crate::sinks::retarget::LiveRetarget::new(crate::sinks::retarget::LiveRetargetOptions {
            character: self.character.clone(),
            map: self.map.clone(),
            export: self.export.clone(),
            partial: self.partial,
            performer,
            expected_poses,
            quiet,
        })
    }
}

/// The sinks that stream live poses: each `Some` target turns its sink on.
#[derive(Debug, Clone, PartialEq)]
pub struct SinksPlan {
    /// VMC (OSC/UDP) to HOST:PORT, at most `vmc_rate` frames a second.
    pub vmc: Option<String>,
    pub vmc_rate: f32,
    /// The live feed and page on HOST:PORT.
    pub web: Option<String>,
    /// The token web clients must present.
    pub web_token: Option<String>,
    /// Rokoko Studio Live to HOST:PORT.
    pub rokoko: Option<String>,
    pub rokoko_rate: f32,
    /// VRChat OSC trackers to HOST:PORT.
    pub vrchat: Option<String>,
    pub vrchat_rate: f32,
    /// ROS 2 (DDS) publishing: on, its domain, namespace (default `/mocap`) and rate (default 100 Hz).
    pub ros2: bool,
    pub ros2_domain: u16,
    pub ros2_namespace: Option<String>,
    pub ros2_rate: Option<f32>,
    /// The performer's name for the sinks that carry one (the Rokoko actor).
    pub performer: Option<String>,
}

impl Default for SinksPlan {
    /// No sink, each rate at its default.
    fn default() -> Self {
        SinksPlan {
            vmc: None,
            vmc_rate: crate::sinks::vmc::DEFAULT_RATE_HZ,
            web: None,
            web_token: None,
            rokoko: None,
            rokoko_rate: crate::sinks::rokoko::DEFAULT_RATE_HZ,
            vrchat: None,
            vrchat_rate: crate::sinks::vrchat::DEFAULT_RATE_HZ,
            ros2: false,
            ros2_domain: 0,
            ros2_namespace: None,
            ros2_rate: None,
            performer: None,
        }
    }
}
