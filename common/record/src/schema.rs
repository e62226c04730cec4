//! The channels of a recording: topic, schema name and JSON Schema.
//!
//! Every channel is JSON-encoded with a `jsonschema` schema, the pair
//! Foxglove reads without a plugin; the pose channels use the schema name
//! `foxglove.PoseInFrame` and its field layout, so the 3D panel shows them
//! as poses. The schemas are written out here rather than generated: they
//! are the file format, and a change to one should be a visible diff.

/// One channel of a recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Channel {
    /// Topic name (`/flight/cycle`, …).
    pub topic: &'static str,
    /// Schema name.
    pub schema_name: &'static str,
    /// The JSON Schema text.
    pub schema: &'static str,
}

/// The message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// The schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

macro_rules! vec3 {
    () => {
        r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]}"#
    };
}
macro_rules! pose {
    () => {
        concat!(
            r#"{"type":"object","properties":{"position":"#,
            vec3!(),
            r#","orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}},"required":["x","y","z","w"]}},"required":["position","orientation"]}"#
        )
    };
}
macro_rules! wrench {
    ($title:literal) => {
        concat!(
            r#"{"type":"object","description":""#,
            $title,
            r#"","properties":{"force":"#,
            vec3!(),
            r#","torque":"#,
            vec3!(),
            r#"},"required":["force","torque"]}"#
        )
    };
}
macro_rules! six {
    () => {
        r#"{"type":"array","items":{"type":"number"},"minItems":6,"maxItems":6}"#
    };
}

/// Every 250 Hz control cycle on flight ([`crate::message::Cycle`]).
pub const FLIGHT_CYCLE: Channel = Channel {
    topic: "/flight/cycle",
    schema_name: "ptwl.FlightCycle",
    schema: concat!(
        r#"{"title":"ptwl.FlightCycle","description":"One control cycle: joints in radians, poses in metres in the robot base, wrenches in N and N·m","type":"object","properties":{"#,
        r#""t_s":{"type":"number","description":"flight time, s"},"session":{"type":"integer"},"#,
        r#""joints_rad":"#,
        six!(),
        r#","joints_cmd_rad":{"oneOf":[{"type":"null"},"#,
        six!(),
        r#"]},"joint_speed_cmd_rad_s":{"oneOf":[{"type":"null"},"#,
        six!(),
        r#"]},"port":"#,
        pose!(),
        r#","attractor":"#,
        pose!(),
        r#","wrench_raw":{"oneOf":[{"type":"null"},"#,
        wrench!("raw F/T reading, sensor axes"),
        r#"]},"wrench":"#,
        wrench!("filtered contact wrench at the port, task axes"),
        r#","wrench_port":"#,
        wrench!("filtered contact wrench, port axes"),
        r#","mode":{"type":"string","enum":["hold","compliant"]},"#,
        r#""behaviour":{"oneOf":[{"type":"null"},{"type":"object","properties":{"name":{"type":"string"},"progress":{"type":"number"}},"required":["name","progress"]}]},"#,
        r#""profile":{"type":"string"},"safety":{"type":["string","null"]},"wrench_fault":{"type":["string","null"]},"#,
        r#""sigma_min":{"type":"number"},"rate_scale":{"type":"number"}},"#,
        r#""required":["t_s","session","joints_rad","port","attractor","wrench","wrench_port","mode","profile","sigma_min","rate_scale"]}"#
    ),
};

const POSE_IN_FRAME: &str = concat!(
    r#"{"title":"foxglove.PoseInFrame","description":"A timestamped pose for an object or reference frame in 3D space","type":"object","properties":{"#,
    r#""timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"#,
    r#""frame_id":{"type":"string"},"pose":"#,
    pose!(),
    r#"}}"#
);

/// The port pose, `foxglove.PoseInFrame` in frame `base`.
pub const FLIGHT_PORT: Channel = Channel {
    topic: "/flight/port_pose",
    schema_name: "foxglove.PoseInFrame",
    schema: POSE_IN_FRAME,
};

/// The attractor pose, `foxglove.PoseInFrame` in frame `base`.
pub const FLIGHT_ATTRACTOR: Channel = Channel {
    topic: "/flight/attractor_pose",
    schema_name: "foxglove.PoseInFrame",
    schema: POSE_IN_FRAME,
};

const EVENT: &str = r#"{"title":"ptwl.Event","type":"object","properties":{"t_s":{"type":"number","description":"seconds on the writer's clock"},"kind":{"type":"string"},"text":{"type":"string"},"detail":{}},"required":["t_s","kind","text"]}"#;

/// Flight's events: EGM sessions, faults, safety stops, link events.
pub const FLIGHT_EVENT: Channel = Channel {
    topic: "/flight/event",
    schema_name: "ptwl.Event",
    schema: EVENT,
};

/// A behaviour's start (parameters, thresholds) and exit (condition).
pub const FLIGHT_BEHAVIOUR: Channel = Channel {
    topic: "/flight/behaviour",
    schema_name: "ptwl.Behaviour",
    schema: concat!(
        r#"{"title":"ptwl.Behaviour","type":"object","properties":{"t_s":{"type":"number"},"phase":{"type":"string","enum":["start","exit"]},"name":{"type":"string"},"command":{"type":["string","null"]},"params":{},"thresholds":{"oneOf":[{"type":"null"},"#,
        six!(),
        r#"]},"exit":{"type":["string","null"]},"exit_detail":{}},"required":["t_s","phase","name"]}"#
    ),
};

const COMMAND: &str = r#"{"title":"ptwl.Command","type":"object","properties":{"t_s":{"type":"number","description":"seconds on the writer's clock"},"id":{"type":"string"},"name":{"type":"string"},"stage":{"type":"string"},"detail":{},"command":{}},"required":["t_s","id","name","stage"]}"#;

/// Every command flight was handed and every stage it reported.
pub const FLIGHT_COMMAND: Channel = Channel {
    topic: "/flight/command",
    schema_name: "ptwl.Command",
    schema: COMMAND,
};

/// Flight's limits and profiles, once at the start of each file.
pub const FLIGHT_CONFIG: Channel = Channel {
    topic: "/flight/config",
    schema_name: "ptwl.FlightConfig",
    schema: r#"{"title":"ptwl.FlightConfig","type":"object","properties":{"hard_force_limit_n":{"type":"number"},"hard_torque_limit_nm":{"type":"number"},"profile_thresholds":{"type":"array"},"notes":{"type":"array"}},"required":["hard_force_limit_n","hard_torque_limit_nm","profile_thresholds"]}"#,
};

/// What the console saw: each telemetry frame with receive time and age.
pub const GROUND_TELEMETRY: Channel = Channel {
    topic: "/ground/telemetry",
    schema_name: "ptwl.GroundTelemetry",
    schema: r#"{"title":"ptwl.GroundTelemetry","type":"object","properties":{"received_s":{"type":"number","description":"ground (link clock) receive time, s"},"age_s":{"type":"number","description":"receive time minus send time, s"},"flight_time_s":{"type":"number"},"seq":{"type":"integer"},"frame":{"type":"object"}},"required":["received_s","age_s","flight_time_s","seq","frame"]}"#,
};

/// Every stage of every command as ground saw it, with ground time.
pub const GROUND_COMMAND: Channel = Channel {
    topic: "/ground/command",
    schema_name: "ptwl.Command",
    schema: COMMAND,
};

/// The link figures over time.
pub const GROUND_LINK: Channel = Channel {
    topic: "/ground/link",
    schema_name: "ptwl.LinkStatus",
    schema: r#"{"title":"ptwl.LinkStatus","type":"object","properties":{"t_s":{"type":"number"},"health":{"type":"string"},"since_heard_s":{"type":["number","null"]},"round_trip_s":{"type":["number","null"]},"one_way_delay_synced_clocks_s":{"type":["number","null"]},"clock_offset_s":{"type":["number","null"]},"loss_rate":{"type":["number","null"]},"blackout":{"type":"boolean"},"heartbeats_received":{"type":"integer"}},"required":["t_s","health","blackout"]}"#,
};

/// Flight's events and link notices as the console received them.
pub const GROUND_EVENT: Channel = Channel {
    topic: "/ground/event",
    schema_name: "ptwl.Event",
    schema: EVENT,
};

/// Everything the console's state was fed, in order, for `replay`.
pub const GROUND_CONSOLE: Channel = Channel {
    topic: "/ground/console",
    schema_name: "ptwl.ConsoleInput",
    schema: r#"{"title":"ptwl.ConsoleInput","description":"one input of the console's state machine (telemetry, stage, flight event, notice, link status, driver snapshot)","type":"object"}"#,
};

/// Every channel this crate writes.
pub const ALL: [Channel; 13] = [
    FLIGHT_CYCLE,
    FLIGHT_PORT,
    FLIGHT_ATTRACTOR,
    FLIGHT_EVENT,
    FLIGHT_BEHAVIOUR,
    FLIGHT_COMMAND,
    FLIGHT_CONFIG,
    GROUND_TELEMETRY,
    GROUND_COMMAND,
    GROUND_LINK,
    GROUND_EVENT,
    GROUND_CONSOLE,
    Channel {
        topic: "/recording/dropped",
        schema_name: "ptwl.Dropped",
        schema: r#"{"title":"ptwl.Dropped","description":"messages the writer could not keep up with since the last report","type":"object","properties":{"dropped":{"type":"integer"}},"required":["dropped"]}"#,
    },
];

/// The channel telling how many messages were dropped.
pub const DROPPED: Channel = ALL[12];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_valid_json_and_names_itself() {
        for c in ALL {
            let v: serde_json::Value =
                serde_json::from_str(c.schema).unwrap_or_else(|e| panic!("{}: {e}", c.topic));
            assert_eq!(v["type"], "object", "{}", c.topic);
            assert_eq!(v["title"], c.schema_name, "{}", c.topic);
        }
    }
}
