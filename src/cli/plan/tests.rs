//! Unit tests of the studio config: parsing, error lines, path resolution and the merge of flags over the file.

use super::*;
use crate::capture::Record;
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
    let (args, given) = run_args(&["mocapd", "run", "--config", "studio.toml"]);
    let plan = full().run_plan(&args, &given).unwrap();
    assert_eq!(plan.exo, "/dev/ttyACM0");
    // The file's full scale on its OpenGloves board; the CyberGlove keeps its own.
    assert_eq!(plan.gloves.len(), 2);
    assert_eq!(plan.gloves[0].model, GloveModel::CyberGlove22);
    assert_eq!(plan.gloves[0].full_scale, 254);
    assert_eq!(plan.gloves[1].model, GloveModel::OpenGloves);
    assert_eq!(plan.gloves[1].full_scale, 1023);
    assert_eq!(plan.performer.as_deref(), Some("Ana"));
    assert_eq!(plan.sinks.vmc.as_deref(), Some("127.0.0.1:40000"));
    assert_eq!(plan.sinks.vmc_rate, 90.0);
    // [sinks.web] without listen: the --web default.
    assert_eq!(plan.sinks.web.as_deref(), Some(DEFAULT_WEB_LISTEN));
    assert_eq!(plan.sinks.web_token.as_deref(), Some("secret"));
    let ch = plan.character.as_ref().expect("[character]");
    assert_eq!(
        ch.map.as_deref(),
        Some(Path::new("/studio/chars/robot-map.toml"))
    );
    assert_eq!(
        plan.calibration.as_deref(),
        Some(Path::new("/studio/ana-gloves.json"))
    );
    assert_eq!(plan.record, Record::NewTake);
    assert_eq!(
        plan.record_dir.as_deref(),
        Some(Path::new("/studio/takes/"))
    );
}

#[test]
fn a_flag_beats_the_file_even_when_it_repeats_the_default() {
    let (args, given) = run_args(&[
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
    let plan = full().run_plan(&args, &given).unwrap();
    assert_eq!(plan.exo, "/dev/ttyACM7");
    // 60 and 4095 are the defaults: only the value source tells them from "not given".
    assert_eq!(plan.sinks.vmc_rate, 60.0);
    assert_eq!(plan.gloves.len(), 1);
    assert_eq!(plan.gloves[0].model, GloveModel::FiveDt14);
    assert_eq!(plan.record, Record::To("here.mcap".into()));
    // Another character: the file's map and export belong to its own character.
    let ch = plan.character.as_ref().expect("--character");
    assert_eq!(ch.character, Path::new("other.glb"));
    assert_eq!(ch.map, None);
    assert_eq!(ch.export, None);
    // Keys the command line did not touch still come from the file.
    assert_eq!(plan.sinks.vmc.as_deref(), Some("127.0.0.1:40000"));
    assert_eq!(plan.performer.as_deref(), Some("Ana"));
    // --glove-full-scale 4095 given beats the file's 1023 on an OpenGloves board.
    let (args, given) = run_args(&[
        "mocapd",
        "run",
        "--config",
        "s.toml",
        "--glove-full-scale",
        "4095",
    ]);
    let plan = full().run_plan(&args, &given).unwrap();
    assert_eq!(plan.gloves[1].model, GloveModel::OpenGloves);
    assert_eq!(plan.gloves[1].full_scale, 4095);
}

#[test]
fn defaults_when_neither_flag_nor_file_says() {
    let (args, given) = run_args(&[
        "mocapd",
        "run",
        "--config",
        "s.toml",
        "--glove",
        "opengloves:auto",
    ]);
    let plan = StudioConfig::parse("[devices]\nexo = \"/dev/ttyACM0\"\n")
        .unwrap()
        .run_plan(&args, &given)
        .unwrap();
    assert_eq!(plan.gloves[0].full_scale, 4095);
    assert_eq!(plan.sinks.vmc_rate, crate::sinks::vmc::DEFAULT_RATE_HZ);
    assert_eq!(plan.sinks.vmc, None);
    assert_eq!(plan.sinks.web, None);
    assert!(plan.gloves.len() == 1 && plan.record == Record::Off && plan.record_dir.is_none());
    // An empty [sinks.vmc] turns VMC on at the default target.
    let s = StudioConfig::parse("[sinks.vmc]\n")
        .unwrap()
        .sinks_plan(&SinkArgs::default(), &Given::default());
    assert_eq!(s.vmc.as_deref(), Some(crate::sinks::vmc::DEFAULT_TARGET));
}

#[test]
fn a_map_without_its_character_is_refused() {
    let c = StudioConfig::parse("[character]\nmap = \"m.toml\"\n").unwrap();
    let e = c
        .character_plan(&LiveCharacterArgs::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("[character]") && e.contains("path"), "{e}");
}

#[test]
fn no_suit_port_names_both_ways_to_give_one() {
    let (args, given) = run_args(&["mocapd", "run", "--config", "s.toml"]);
    let e = StudioConfig::default()
        .run_plan(&args, &given)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--exo") && e.contains("[devices]"), "{e}");
    let (args, given) = run_args(&["mocapd", "run"]);
    let e = run_plan(&args, &given).unwrap_err().to_string();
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
    let c = StudioConfig::parse(include_str!("../../../dist/studio.toml")).unwrap();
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
    let (args, given) = run_args(&["mocapd", "run", "--exo", "/dev/x"]);
    let plan = c.run_plan(&args, &given).unwrap();
    assert_eq!(
        plan.sinks.rokoko.as_deref(),
        Some(crate::sinks::rokoko::DEFAULT_TARGET)
    );
    assert_eq!(plan.sinks.rokoko_rate, 90.0);
    assert_eq!(plan.sinks.vrchat.as_deref(), Some("127.0.0.1:9100"));
    assert_eq!(
        plan.sinks.vrchat_rate,
        crate::sinks::vrchat::DEFAULT_RATE_HZ
    );
    assert_eq!(plan.sinks.performer.as_deref(), Some("Ana"));
    assert_eq!(plan.performer.as_deref(), Some("Ana"));
    // A flag beats the file.
    let (args, given) = run_args(&["mocapd", "run", "--exo", "/dev/x", "--rokoko-rate", "30"]);
    let plan = c.run_plan(&args, &given).unwrap();
    assert_eq!(plan.sinks.rokoko_rate, 30.0);
    // Faster than Blender's receiver reads: refused, on one line naming the key.
    let e = StudioConfig::parse("[sinks.rokoko]\nrate = 120\n").unwrap_err();
    assert!(e.starts_with(":2: [sinks.rokoko] rate: "), "{e}");
    assert!(e.contains("100"), "{e}");
}

#[test]
fn demo_takes_the_same_merge_and_turns_every_sink_on_without_one() {
    let (cli, given) = Given::parse_from(["mocapd", "demo", "--config", "s.toml"]).unwrap();
    let Command::Demo {
        retarget, sinks, ..
    } = cli.command
    else {
        panic!("not demo")
    };
    let plan = full()
        .demo_plan(
            None, None, None, None, false, &retarget, &sinks, &given, None,
        )
        .unwrap();
    // The file's VMC and web sinks; the file names no other, so no default fills in.
    assert_eq!(plan.sinks.vmc.as_deref(), Some("127.0.0.1:40000"));
    assert_eq!(plan.sinks.vmc_rate, 90.0);
    assert_eq!(plan.sinks.rokoko, None);
    assert_eq!(
        plan.record_dir.as_deref(),
        Some(Path::new("/studio/takes/"))
    );
    assert!(plan.character.is_some());
    let plan = StudioConfig::default()
        .demo_plan(
            None, None, None, None, false, &retarget, &sinks, &given, None,
        )
        .unwrap();
    assert_eq!(
        plan.sinks.rokoko.as_deref(),
        Some(crate::sinks::rokoko::DEFAULT_TARGET)
    );
    assert_eq!(
        plan.sinks.web.as_deref(),
        Some(crate::sinks::web::DEFAULT_LISTEN)
    );
    let plan = full()
        .demo_plan(
            None, None, None, None, true, &retarget, &sinks, &given, None,
        )
        .unwrap();
    assert_eq!((plan.sinks.vmc, plan.sinks.web), (None, None));
}
