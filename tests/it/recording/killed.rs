//! A killed writer, in process and a real SIGKILLed child process, is recovered up to its last flush.

use super::*;
use mocapd::recording::Take;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn killed_writer_is_recovered_up_to_its_last_flush() {
    let ops = fixture(2, 1500);
    let path = temp_path("killed-in-process");
    let copy = temp_path("killed-in-process-copy");
    let flushes = [900, 2500, 4000];
    let stop = 4000 + 300; // < 1 MiB past the last flush: still in the open chunk
    let mut snapshot = None;
    let w = write_ops(&path, &ops, |w, done| {
        if flushes.contains(&done) {
            w.flush().unwrap();
        }
        if done == stop {
            // What a SIGKILL here would leave on disk.
            snapshot = Some(std::fs::read(&path).unwrap());
        }
    });
    w.finish().unwrap();
    std::fs::write(&copy, snapshot.unwrap()).unwrap();

    let recovered = Take::open(&copy).unwrap();
    assert_take(&recovered, &expected(&ops[..4000], true));
    // The writer went on to finish the real file normally.
    assert_take(&Take::open(&path).unwrap(), &expected(&ops, false));

    // A writer that is never finished nor dropped (mem::forget) leaves only flushed chunks too.
    let forgotten = temp_path("forgotten");
    let mut w = write_ops(&forgotten, &ops[..600], |_, _| {});
    w.flush().unwrap();
    std::mem::forget(w);
    assert_take(
        &Take::open(&forgotten).unwrap(),
        &expected(&ops[..600], true),
    );
    remove(&[&path, &copy, &forgotten]);
}
#[test]
fn killed_child_writer_is_recovered() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let path = temp_path("killed-child");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "recording::child_writer_entry",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let flushed_writes: usize = loop {
        let Some(line) = lines.next() else {
            let status = child.wait().unwrap();
            panic!("child writer exited ({status}) before its third flush");
        };
        let line = line.unwrap();
        if let Some(rest) = line.strip_prefix("FLUSHED ") {
            let (n, writes) = rest.split_once(' ').unwrap();
            if n == "3" {
                break writes.parse().unwrap();
            }
        }
    };
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "child was killed: {status}");

    let ops = fixture(3, 3000);
    let take = Take::open(&path).unwrap();
    assert!(take.recovered);
    let n = message_count(&take);
    assert!(
        n >= flushed_writes,
        "recovered {n} messages, {flushed_writes} were flushed"
    );
    assert_take(&take, &expected(&ops[..n], true));
    remove(&[&path]);
}
