//! What the latency bench measures beside the poses: CPU time per thread, the load average, a Foxglove client.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Samples every thread's CPU time (`/proc/self/task/*/stat`, utime + stime) every 100 ms until `stop`, so a
/// thread that ended is counted at its last sample; the total per thread name, largest first.
pub(crate) struct ThreadCpu(std::thread::JoinHandle<Vec<(String, u64)>>);

impl ThreadCpu {
    pub(crate) fn start(stop: Arc<AtomicBool>) -> Self {
        let before = Self::sample();
        ThreadCpu(std::thread::spawn(move || {
            let mut last: HashMap<u64, (String, u64)> = HashMap::new();
            while !stop.load(Ordering::Relaxed) {
                last.extend(Self::sample());
                std::thread::sleep(Duration::from_millis(100));
            }
            let mut by_name: HashMap<String, u64> = HashMap::new();
            for (tid, (name, ticks)) in last {
                let was = before.get(&tid).map_or(0, |b| b.1);
                *by_name.entry(name).or_default() += ticks.saturating_sub(was);
            }
            // USER_HZ is 100 on Linux: a tick is 10 ms.
            let mut v: Vec<(String, u64)> = by_name.into_iter().map(|(n, t)| (n, t * 10)).collect();
            v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            v
        }))
    }

    fn sample() -> HashMap<u64, (String, u64)> {
        let mut out = HashMap::new();
        let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
            return out;
        };
        for e in dir.flatten() {
            let Some(tid) = e.file_name().to_str().and_then(|t| t.parse::<u64>().ok()) else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
                continue;
            };
            // `tid (comm) state ...`: the comm may hold spaces; the fields after it are split on spaces.
            let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
                continue;
            };
            let name = stat[open + 1..close].to_string();
            let f: Vec<&str> = stat[close + 2..].split(' ').collect();
            // utime and stime are fields 14 and 15 of the line, 12 and 13 after the state.
            let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
            out.insert(tid, (name, ticks(11) + ticks(12)));
        }
        out
    }

    pub(crate) fn join(self) -> std::thread::Result<Vec<(String, u64)>> {
        self.0.join()
    }
}

/// The 1-minute load average (Linux), for the conditions line.
pub(crate) fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "?".into())
}

/// A Foxglove WebSocket client on `addr`: subscribes to every advertised channel and reads until `stop`; returns
/// the binary messages it received.
pub(crate) fn foxglove_client(
    addr: std::net::SocketAddr,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    use tungstenite::client::IntoClientRequest;
    std::thread::spawn(move || {
        let stream = std::net::TcpStream::connect(addr).expect("connect to the web sink");
        stream
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let mut req = format!("ws://{addr}/").into_client_request().unwrap();
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            "foxglove.websocket.v1".parse().unwrap(),
        );
        let (mut ws, _) = tungstenite::client(req, stream).expect("websocket handshake");
        let (mut binary, mut next_id) = (0u64, 0u32);
        while !stop.load(Ordering::Relaxed) {
            match ws.read() {
                Ok(tungstenite::Message::Text(t)) => {
                    let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap_or_default();
                    if v["op"] == "advertise" {
                        let subs: Vec<serde_json::Value> = v["channels"]
                            .as_array()
                            .into_iter()
                            .flatten()
                            .map(|c| {
                                next_id += 1;
                                serde_json::json!({ "id": next_id, "channelId": c["id"] })
                            })
                            .collect();
                        let msg = serde_json::json!({ "op": "subscribe", "subscriptions": subs });
                        ws.send(tungstenite::Message::text(msg.to_string()))
                            .expect("subscribe");
                    }
                }
                Ok(tungstenite::Message::Binary(_)) => binary += 1,
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => break,
            }
        }
        binary
    })
}
