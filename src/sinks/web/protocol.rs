//! The Foxglove WebSocket protocol (`foxglove.websocket.v1`), server side, as far as we speak it: `serverInfo`,
//! `advertise`, the client's `subscribe`/`unsubscribe`, and binary Message Data frames (opcode 0x01, u32 LE
//! subscription id, u64 LE log time ns, payload).

use serde_json::{json, Value};

/// The subprotocol clients must ask for.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Binary opcode of Message Data.
pub(super) const OP_MESSAGE_DATA: u8 = 0x01;
/// Bytes before the payload in a Message Data frame.
pub const MESSAGE_HEADER: usize = 1 + 4 + 8;

/// A channel we advertise.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Channel {
    pub id: u32,
    pub topic: String,
    pub schema_name: &'static str,
    pub schema: &'static str,
}

/// The `serverInfo` message.
pub(super) fn server_info(session: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": concat!("mocapd ", env!("CARGO_PKG_VERSION")),
        "capabilities": [],
        "supportedEncodings": ["json"],
        "metadata": { "frames": "world (Z up) > root (Y up humanoid) > HumanBodyBones" },
        "sessionId": session,
    })
    .to_string()
}

/// The `advertise` message for `channels`.
pub(super) fn advertise(channels: &[Channel]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .map(|c| {
            json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": "json",
                "schemaName": c.schema_name,
                "schema": c.schema,
                "schemaEncoding": "jsonschema",
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": list }).to_string()
}

/// A Message Data frame into `out` (cleared first).
pub fn message_data(out: &mut Vec<u8>, subscription: u32, log_time_ns: u64, payload: &[u8]) {
    out.clear();
    out.reserve(MESSAGE_HEADER + payload.len());
    out.push(OP_MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&log_time_ns.to_le_bytes());
    out.extend_from_slice(payload);
}

/// What a client's text message asks.
#[derive(Debug, PartialEq, Eq)]
pub enum ClientOp {
    /// (subscription id, channel id) pairs.
    Subscribe(Vec<(u32, u32)>),
    Unsubscribe(Vec<u32>),
    /// Anything else (ignored).
    Other,
}

/// Parses a client's text message; malformed ones are `Other`.
pub fn client_op(text: &str) -> ClientOp {
    let Ok(v) = serde_json::from_str::<Value>(text) else {
        return ClientOp::Other;
    };
    let u32_of = |v: &Value| v.as_u64().and_then(|x| u32::try_from(x).ok());
    match v["op"].as_str() {
        Some("subscribe") => ClientOp::Subscribe(
            v["subscriptions"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|s| Some((u32_of(&s["id"])?, u32_of(&s["channelId"])?)))
                        .collect()
                })
                .unwrap_or_default(),
        ),
        Some("unsubscribe") => ClientOp::Unsubscribe(
            v["subscriptionIds"]
                .as_array()
                .map(|a| a.iter().filter_map(u32_of).collect())
                .unwrap_or_default(),
        ),
        _ => ClientOp::Other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_data_layout() {
        let mut out = vec![9, 9, 9];
        message_data(&mut out, 0x0102_0304, 0x1122_3344_5566_7788, b"{}");
        assert_eq!(
            out,
            [
                0x01, 0x04, 0x03, 0x02, 0x01, 0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, b'{',
                b'}'
            ]
        );
        assert_eq!(out.len(), MESSAGE_HEADER + 2);
    }

    #[test]
    fn client_ops_parse_and_junk_is_ignored() {
        assert_eq!(
            client_op(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":1},{"id":7,"channelId":3}]}"#
            ),
            ClientOp::Subscribe(vec![(0, 1), (7, 3)])
        );
        assert_eq!(
            client_op(r#"{"op":"unsubscribe","subscriptionIds":[7]}"#),
            ClientOp::Unsubscribe(vec![7])
        );
        for junk in [
            "",
            "null",
            "{",
            r#"{"op":"subscribe"}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":99999999999}]}"#,
        ] {
            let op = client_op(junk);
            let harmless = match &op {
                ClientOp::Other => true,
                ClientOp::Subscribe(v) => v.is_empty(),
                ClientOp::Unsubscribe(_) => false,
            };
            assert!(harmless, "{junk}: {op:?}");
        }
    }

    #[test]
    fn advertise_names_json_channels_with_jsonschema() {
        let a: Value = serde_json::from_str(&advertise(&[Channel {
            id: 1,
            topic: "/tf".into(),
            schema_name: crate::formats::foxglove::FRAME_TRANSFORMS,
            schema: crate::formats::foxglove::FRAME_TRANSFORMS_SCHEMA,
        }]))
        .unwrap();
        assert_eq!(a["op"], "advertise");
        let c = &a["channels"][0];
        assert_eq!(
            (c["encoding"].as_str(), c["schemaEncoding"].as_str()),
            (Some("json"), Some("jsonschema"))
        );
        let info: Value = serde_json::from_str(&server_info("s")).unwrap();
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(info["supportedEncodings"][0], "json");
    }
}
