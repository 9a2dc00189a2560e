//! Unit tests of the studio config: parsing, error lines, path resolution and the merge of flags over the file.

use super::*;
use crate::cli::{Command, Given};
use std::path::Path;

const FULL: &str = r#"
[devices]
exo = "/dev/ttyACM0"
glove_full_scale = 1023
[[devices.glove]]
model = "cyberglove22"
path = "/dev/ttyUSB0"
hand = "left"
[[devices.glove]]
model = "opengloves"
path = "auto"
[performer]
name = "Ana"
calibration = "ana-gloves.json"
[character]
path = "chars/robot.glb"
map = "chars/robot-map.toml"
export = "/abs/out/robot.glb"
[sinks.vmc]
target = "127.0.0.1:40000"
rate = 90
[sinks.web]
token = "secret"
[recording]
folder = "takes/"
record = true
"#;

fn run_args(cmdline: &[&str]) -> (RunArgs, Given) {
    let (cli, given) = Given::parse_from(cmdline).unwrap();
    let Command::Run(args) = cli.command else {
        panic!("not run")
    };
    (args, given)
}

fn full() -> StudioConfig {
    let mut c = StudioConfig::parse(FULL).unwrap();
    c.resolve_paths(Path::new("/studio"));
    c
}

#[test]
fn every_section_parses_and_relative_paths_join_the_config_folder() {
    let c = full();
    assert_eq!(c.devices.exo.as_deref(), Some("/dev/ttyACM0"));
    assert_eq!(c.devices.glove.len(), 2);
    assert_eq!(c.devices.glove[0].model, GloveModel::CyberGlove22);
    assert_eq!(c.devices.glove[0].hand, Some(Hand::Left));
    assert_eq!(c.devices.glove[1].hand, None);
    assert_eq!(
        c.performer.calibration.as_deref(),
        Some(Path::new("/studio/ana-gloves.json"))
    );
    assert_eq!(
        c.character.path.as_deref(),
        Some(Path::new("/studio/chars/robot.glb"))
    );
    // Absolute paths stay; device paths are never joined.
    assert_eq!(
        c.character.export.as_deref(),
        Some(Path::new("/abs/out/robot.glb"))
    );
    assert_eq!(c.devices.glove[1].path, "auto");
    assert_eq!(
        c.recording.folder.as_deref(),
        Some(Path::new("/studio/takes/"))
    );
    assert!(c.recording.record);
    let g = c.gloves();
    assert_eq!((g[0].full_scale, g[1].full_scale), (254, 4095));
}

#[test]
fn the_file_fills_what_the_command_line_left_out() {
    let (mut args, given) = run_args(&["mocapd", "run", "--config", "studio.toml"]);
    full().apply_run(&mut args, &given).unwrap();
    assert_eq!(args.exo.as_deref(), Some("/dev/ttyACM0"));
    assert_eq!(args.glove_full_scale, 1023);
    assert_eq!(args.glove.len(), 2);
    assert_eq!(args.performer.as_deref(), Some("Ana"));
    assert_eq!(args.sinks.vmc.as_deref(), Some("127.0.0.1:40000"));
    assert_eq!(args.sinks.vmc_rate, 90.0);
    // [sinks.web] without listen: the --web default.
    assert_eq!(args.sinks.web.as_deref(), Some(DEFAULT_WEB_LISTEN));
    assert_eq!(args.sinks.web_token.as_deref(), Some("secret"));
    assert_eq!(
        args.retarget.map.as_deref(),
        Some(Path::new("/studio/chars/robot-map.toml"))
    );
    assert!(args.record_new && args.record.is_none());
}

#[test]
fn a_flag_beats_the_file_even_when_it_repeats_the_default() {
    let (mut args, given) = run_args(&[
        "mocapd",
        "run",
        "--config",
        "s.toml",
        "--exo",
        "/dev/ttyACM7",
        "--vmc-rate",
        "60",
        "--glove-full-scale",
        "4095",
        "--glove",
        "5dt14:auto",
        "--record",
        "here.mcap",
        "--character",
        "other.glb",
    ]);
    full().apply_run(&mut args, &given).unwrap();
    assert_eq!(args.exo.as_deref(), Some("/dev/ttyACM7"));
    // 60 and 4095 are the defaults: only the value source tells them from "not given".
    assert_eq!(args.sinks.vmc_rate, 60.0);
    assert_eq!(args.glove_full_scale, 4095);
    assert_eq!(args.glove.len(), 1);
    assert_eq!(args.glove[0].model, GloveModel::FiveDt14);
    assert_eq!(args.record.as_deref(), Some(Path::new("here.mcap")));
    assert!(!args.record_new);
    // Another character: the file's map and export belong to its own character.
    assert_eq!(
        args.retarget.character.as_deref(),
        Some(Path::new("other.glb"))
    );
    assert_eq!(args.retarget.map, None);
    assert_eq!(args.retarget.export, None);
    // Keys the command line did not touch still come from the file.
    assert_eq!(args.sinks.vmc.as_deref(), Some("127.0.0.1:40000"));
    assert_eq!(args.performer.as_deref(), Some("Ana"));
}

#[test]
fn defaults_when_neither_flag_nor_file_says() {
    let (mut args, given) = run_args(&["mocapd", "run", "--config", "s.toml"]);
    StudioConfig::parse("[devices]\nexo = \"/dev/ttyACM0\"\n")
        .unwrap()
        .apply_run(&mut args, &given)
        .unwrap();
    assert_eq!(args.glove_full_scale, 4095);
    assert_eq!(args.sinks.vmc_rate, crate::sinks::vmc::DEFAULT_RATE_HZ);
    assert_eq!(args.sinks.vmc, None);
    assert_eq!(args.sinks.web, None);
    assert!(args.glove.is_empty() && !args.record_new && args.record_dir.is_none());
    // An empty [sinks.vmc] turns VMC on at the default target.
    let mut s = SinkArgs::default();
    StudioConfig::parse("[sinks.vmc]\n")
        .unwrap()
        .apply_sinks(&mut s, &Given::default());
    assert_eq!(s.vmc.as_deref(), Some(crate::sinks::vmc::DEFAULT_TARGET));
}

#[test]
fn a_map_without_its_character_is_refused() {
    let c = StudioConfig::parse("[character]\nmap = \"m.toml\"\n").unwrap();
    let e = c
        .apply_character(&mut LiveCharacterArgs::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("[character]") && e.contains("path"), "{e}");
}

#[test]
fn no_suit_port_names_both_ways_to_give_one() {
    let (args, _) = run_args(&["mocapd", "run", "--config", "s.toml"]);
    let e = require_exo(&args).unwrap_err().to_string();
    assert!(e.contains("--exo") && e.contains("[devices]"), "{e}");
    let (args, _) = run_args(&["mocapd", "run"]);
    let e = require_exo(&args).unwrap_err().to_string();
    assert!(e.contains("--exo") && e.contains("--config"), "{e}");
}

#[test]
fn errors_are_one_line_with_line_table_and_key() {
    let e = StudioConfig::parse("[devices]\nexo = \"/dev/x\"\nexoo = 1\n").unwrap_err();
    assert!(!e.contains('\n'), "{e}");
    assert!(
        e.starts_with(":3: [devices] exoo: unknown key `exoo`"),
        "{e}"
    );
    let e = StudioConfig::parse("[sinks.vmc]\nrate = \"fast\"\n").unwrap_err();
    assert!(e.starts_with(":2: [sinks.vmc] rate: "), "{e}");
    assert!(e.contains("fast"), "{e}");
    let e = StudioConfig::parse("[[devices.glove]]\nmodel = \"mitten\"\npath = \"auto\"\n")
        .unwrap_err();
    assert!(e.starts_with(":2: [devices.glove] model: "), "{e}");
    assert!(e.contains("mitten"), "{e}");
    let e = StudioConfig::parse("[sinkz]\n").unwrap_err();
    assert!(e.starts_with(":1: [sinkz] unknown key `sinkz`"), "{e}");
}

#[test]
fn the_shipped_example_parses() {
    let c = StudioConfig::parse(include_str!("../../dist/studio.toml")).unwrap();
    assert_eq!(c.devices.exo.as_deref(), Some("/dev/ttyACM0"));
    assert_eq!(c.devices.glove.len(), 2);
    assert_eq!(c.performer.name.as_deref(), Some("Ana"));
    assert!(c.sinks.vmc.is_some());
    let web = c.sinks.web.as_ref().expect("[sinks.web]");
    assert_eq!(web.listen.as_deref(), Some("127.0.0.1:8765"));
    assert!(c.recording.record);
}

#[test]
fn rokoko_and_vrchat_tables_turn_their_sinks_on_and_carry_the_performer() {
    let c = StudioConfig::parse(
        "[performer]\nname = \"Ana\"\n[sinks.rokoko]\nrate = 90\n[sinks.vrchat]\ntarget = \"127.0.0.1:9100\"\n",
    )
    .unwrap();
    let (mut args, given) = run_args(&["mocapd", "run", "--exo", "/dev/x"]);
    c.apply_run(&mut args, &given).unwrap();
    assert_eq!(
        args.sinks.rokoko.as_deref(),
        Some(crate::sinks::rokoko::DEFAULT_TARGET)
    );
    assert_eq!(args.sinks.rokoko_rate, 90.0);
    assert_eq!(args.sinks.vrchat.as_deref(), Some("127.0.0.1:9100"));
    assert_eq!(
        args.sinks.vrchat_rate,
        crate::sinks::vrchat::DEFAULT_RATE_HZ
    );
    assert_eq!(args.sinks.performer.as_deref(), Some("Ana"));
    assert_eq!(args.performer.as_deref(), Some("Ana"));
    // A flag beats the file.
    let (mut args, given) = run_args(&["mocapd", "run", "--exo", "/dev/x", "--rokoko-rate", "30"]);
    c.apply_run(&mut args, &given).unwrap();
    assert_eq!(args.sinks.rokoko_rate, 30.0);
    // Faster than Blender's receiver reads: refused, on one line naming the key.
    let e = StudioConfig::parse("[sinks.rokoko]\nrate = 120\n").unwrap_err();
    assert!(e.starts_with(":2: [sinks.rokoko] rate: "), "{e}");
    assert!(e.contains("100"), "{e}");
}
